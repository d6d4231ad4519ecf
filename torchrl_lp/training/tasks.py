"""Tasks: what the training loop needs from an env (its factory, loop-mask metric and models), by env name.

A task knows nothing about algorithms beyond which network shape fits its observations; the algorithms know nothing
about envs beyond the :class:`Task` fields. A user's env needs no code here: its config names its factory by
``_target_`` (see :func:`env_task`), e.g. ``my_conf/env/my_env.yaml`` (``torchrl-lp-train --config-dir my_conf
env=my_env``)::

    name: my_env
    kwargs:
      make_env: {_target_: my_package.make_env, _partial_: true}  # (num_envs, seed) -> EnvBase
      observation_key: observation                              # what the policy reads
      max_steps: 50                                             # the episode step limit
    metric: {_target_: torchrl_lp.transforms.ExactMatch, key: observation}  # the loop mask's "same state"
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import torch
from hydra.utils import instantiate
from torch import nn
from torchrl.envs import EnvBase, StepCounter, TransformedEnv

from torchrl_lp.transforms import SimilarityMetric

__all__ = ["Task", "TASKS", "env_task", "finite_task", "frozenlake_task", "make_task"]

UNKNOWN_TASK_ERR = (
    "Unknown env {name!r}; choose one of {choices}, or name your env's factory in its config: "
    "env.kwargs.make_env={{_target_: my_package.make_env, _partial_: true}} (see torchrl_lp.training.tasks)."
)
FACTORY_ERR = "env.kwargs.make_env must be a callable (num_envs, seed) -> EnvBase, got {value!r}."
MISSING_KEY_ERR = "env {name!r}: its env has no {key!r} observation (it has {keys}); the training loop needs it."


@dataclass
class Task:
    """An env as the training loop sees it.

    Attributes:
        name: the env's name in configs and results.
        make_env: ``(num_envs, seed) -> EnvBase`` with ``batch_size=[num_envs]``, a categorical ``action``,
            ``step_count``, ``success`` and (optionally) ``risk_area``; its episodes end within ``max_steps`` steps.
        max_steps: the env's own step limit (truncation), so that one row of ``max_steps`` frames holds an episode.
        metric: the loop mask's similarity metric (reads privileged keys; the policy never does).
        q_network: ``(env) -> (module, in_key)`` for QL/MC.
        ppo_network: ``(env) -> (module, in_key)`` for PPO (a torso with ``policy_head``/``value_head``).
        tabular: whether ``q_network`` is a Q-table (the paper's grid-world model, trained by plain SGD).
        exact_success: ``(q_table) -> float``, the exact success of a learned Q-table's greedy policy, where the env's
            model is known (the cliff, FrozenLake); the loop logs it every iteration, so it must be cheap.
        final_analysis: ``(q_table or None, *, gamma, plot_path) -> dict``, the exact figures ``results.json`` gets at
            the end (the optimum, the discounted-optimal policy's success and, given a Q-table, its analysis: the
            greedy success of the lowest index and under every tie-break, worst, best and uniform; a plot at
            ``plot_path`` unless None), where the env's model is known.
        optimal_success_rate: the exact optimum where it is known (the cliff, FrozenLake), else None.
        layout: the cliff's ASCII map (for its exact analysis and plots), else None.
        p_slip: the cliff's slip probability, else None.
        make_eval_env: like ``make_env``, for evaluation where it must differ from training (the grasp env trains from
            random starts but is evaluated from its fixed start); None: ``make_env``.
        make_video_env: ``(seed) -> EnvBase``, one env that emits ``pixels`` (uint8 ``[H, W, 3]`` or float ``[3, H, W]``
            in [0, 1]) for recorded episodes, where the eval env does not (the cliff renders only on request); None:
            the eval env with one sub-env.
    """

    name: str
    make_env: Callable[[int, int | None], EnvBase]
    max_steps: int
    metric: SimilarityMetric
    q_network: Callable[[EnvBase], tuple[nn.Module, str]]
    ppo_network: Callable[[EnvBase], tuple[nn.Module, str]]
    tabular: bool = False
    exact_success: Callable[[torch.Tensor], float] | None = None
    final_analysis: Callable[..., dict[str, Any]] | None = None
    optimal_success_rate: float | None = None
    layout: str | None = None
    p_slip: float | None = None
    make_eval_env: Callable[[int, int | None], EnvBase] | None = None
    make_video_env: Callable[[int | None], EnvBase] | None = None

    def eval_env(self, num_envs: int, seed: int | None) -> EnvBase:
        return (self.make_eval_env or self.make_env)(num_envs, seed)

    def video_env(self, seed: int | None) -> EnvBase:
        return self.make_video_env(seed) if self.make_video_env is not None else self.eval_env(1, seed)


def num_actions(env: EnvBase) -> int:
    return int(env.action_spec_unbatched.space.n)


def _tabular_networks(observation_size: Callable[[EnvBase], int]):
    """A Q-table over the int ``observation`` and an MLP over ``observation_onehot`` (``observation_size(env)``
    wide)."""
    from torchrl_lp.models import PPOMLPNet, QTable

    def q_network(env: EnvBase) -> tuple[nn.Module, str]:
        return QTable(num_states=observation_size(env), num_actions=num_actions(env)), "observation"

    def ppo_network(env: EnvBase) -> tuple[nn.Module, str]:
        return PPOMLPNet(in_features=observation_size(env), num_actions=num_actions(env)), "observation_onehot"

    return q_network, ppo_network


def _exact_hooks(model, plot: Callable[[torch.Tensor, Any], Any] | None, **model_kwargs):
    """The ``exact_success`` and ``final_analysis`` hooks of a task whose model is known (a
    :class:`~torchrl_lp.analysis.FiniteMDP`, or a cliff layout with ``p_slip`` and ``max_steps``): ``plot(q_table,
    path)``, where given, draws a time-blind table."""
    from torchrl_lp.analysis import as_finite_mdp, exact_references, greedy_success, q_table_summary

    mdp = as_finite_mdp(model, **model_kwargs)  # built once: the per-iteration hook only evaluates a policy

    def exact_success(q_table: torch.Tensor) -> float:
        return float(greedy_success(mdp, q_table))

    def final_analysis(q_table: torch.Tensor | None, *, gamma: float, plot_path=None) -> dict[str, Any]:
        out = exact_references(mdp, gamma=gamma)
        if q_table is not None:
            out.update(q_table_summary(model, q_table, **model_kwargs))
            if plot is not None and plot_path is not None and q_table.shape[0] == mdp.n_states:
                plot(q_table, plot_path)
        return out

    return exact_success, final_analysis


def cliff_task(
    *, metric: SimilarityMetric, layout: str | None = None, p_slip: float = 0.1, max_steps: int = 30
) -> Task:
    from torchrl_lp.analysis import optimal_success_rate
    from torchrl_lp.envs.cliff import DEFAULT_LAYOUT, SlipCliffEnv
    from torchrl_lp.plotting.grid import plot_value_heatmap

    layout = DEFAULT_LAYOUT if layout is None else layout

    def make_env(num_envs: int, seed: int | None) -> EnvBase:
        return SlipCliffEnv(layout, p_slip=p_slip, max_steps=max_steps, batch_size=[num_envs], seed=seed)

    def plot(q_table: torch.Tensor, path) -> None:
        plot_value_heatmap(layout, q_table, path, show_q_values=True, title=path.parent.name)

    q_network, ppo_network = _tabular_networks(lambda env: env.observation_spec["observation_onehot"].shape[-1])
    exact_success, final_analysis = _exact_hooks(layout, plot, p_slip=p_slip, max_steps=max_steps)
    return Task(
        name="cliff",
        make_env=make_env,
        max_steps=max_steps,
        metric=metric,
        q_network=q_network,
        ppo_network=ppo_network,
        tabular=True,
        exact_success=exact_success,
        final_analysis=lambda q_table, **kwargs: {"layout": layout, **final_analysis(q_table, **kwargs)},
        optimal_success_rate=optimal_success_rate(layout, p_slip=p_slip, max_steps=max_steps).success_rate,
        layout=layout,
        p_slip=p_slip,
        make_video_env=lambda seed: SlipCliffEnv(
            layout, p_slip=p_slip, max_steps=max_steps, seed=seed, render_mode="rgb_array"
        ),
    )


FROZENLAKE_IDS = {"4x4": "FrozenLake-v1", "8x8": "FrozenLake8x8-v1"}  # each with gymnasium's own step limit
FROZENLAKE_MAP_ERR = "env.kwargs.map_name must be one of {choices}, got {value!r}."


def frozenlake_task(
    *, metric: SimilarityMetric, map_name: str = "4x4", is_slippery: bool = True, max_steps: int | None = None
) -> Task:
    """Gymnasium's FrozenLake, stepped from its own transition table by a batched
    :class:`~torchrl_lp.envs.finite.FiniteMDPEnv`: reach the goal within the step limit on (slippery) ice.

    Keyword Args:
        metric: the loop mask's similarity metric (``ExactMatch("observation")``: the cell).
        map_name: ``"4x4"`` or ``"8x8"``.
        is_slippery: each move goes the chosen way or either perpendicular one, 1/3 each.
        max_steps: the step limit; None: gymnasium's (``FrozenLake-v1``: 100, ``FrozenLake8x8-v1``: 200).

    Examples:
        >>> from torchrl_lp.transforms import ExactMatch
        >>> task = frozenlake_task(metric=ExactMatch("observation"), map_name="8x8")
        >>> task.max_steps, round(task.optimal_success_rate, 4)
        (200, 0.9132)
    """
    import gymnasium as gym

    from torchrl_lp.analysis import FiniteMDP
    from torchrl_lp.plotting.grid import plot_value_heatmap

    if map_name not in FROZENLAKE_IDS:
        raise ValueError(FROZENLAKE_MAP_ERR.format(choices=sorted(FROZENLAKE_IDS), value=map_name))
    gym_env = gym.make(FROZENLAKE_IDS[map_name], is_slippery=bool(is_slippery))
    mdp = FiniteMDP.from_gymnasium(gym_env, max_steps=max_steps)
    # The map drawn as a cliff layout (holes as cliff cells, slippery ice as slip cells), the Q-table in its action
    # order (FrozenLake: left, down, right, up; the drawing: up, right, down, left).
    drawing = [
        "".join({"S": "S", "F": "~" if is_slippery else ".", "H": "C", "G": "G"}[c.decode()] for c in row)
        for row in gym_env.unwrapped.desc
    ]

    def plot(q_table: torch.Tensor, path) -> None:
        plot_value_heatmap(drawing, q_table[:, [3, 2, 1, 0]], path, show_q_values=True, title=path.parent.name)

    labels = {"map_name": map_name, "is_slippery": bool(is_slippery)}
    return finite_task("frozenlake", mdp, metric=metric, plot=plot, labels=labels)


def finite_task(
    name: str,
    mdp,
    *,
    metric: SimilarityMetric,
    plot: Callable[[torch.Tensor, Any], Any] | None = None,
    labels: dict[str, Any] | None = None,
) -> Task:
    """Any :class:`~torchrl_lp.analysis.FiniteMDP` as a task: a batched :class:`~torchrl_lp.envs.finite.FiniteMDPEnv`,
    a Q-table (or an MLP over the one-hot state), and the exact hooks (optimum, discounted-greedy success, a learned
    table's exact success and uniformity measures).

    Args:
        name: the env's name in configs and results.
        mdp: the model.

    Keyword Args:
        metric: the loop mask's similarity metric (``ExactMatch("observation")``: the state).
        plot: ``(q_table, path) -> None`` draws a learned table (``q_values.png``); None: no drawing.
        labels: extra ``results.json`` entries (e.g. the map's name).

    Examples:
        >>> from torchrl_lp.analysis import FiniteMDP
        >>> from torchrl_lp.transforms import ExactMatch
        >>> mdp = FiniteMDP.from_table(
        ...     {0: {0: [(0.5, 1), (0.5, 0)]}, 1: {0: [(1.0, 1)]}}, goal=[1], start=0, max_steps=2
        ... )
        >>> task = finite_task("coin", mdp, metric=ExactMatch("observation"))
        >>> task.optimal_success_rate, task.final_analysis(None, gamma=1.0)
        (0.75, {'optimal_success_rate': 0.75, 'discounted_optimal_success': 0.75})
    """
    from torchrl_lp.analysis import optimal_success_rate
    from torchrl_lp.envs.finite import FiniteMDPEnv

    def make_env(num_envs: int, seed: int | None) -> EnvBase:
        return FiniteMDPEnv(mdp, batch_size=[num_envs], seed=seed)

    q_network, ppo_network = _tabular_networks(lambda env: mdp.n_states)
    exact_success, final_analysis = _exact_hooks(mdp, plot)
    return Task(
        name=name,
        make_env=make_env,
        max_steps=mdp.max_steps,
        metric=metric,
        q_network=q_network,
        ppo_network=ppo_network,
        tabular=True,
        exact_success=exact_success,
        final_analysis=lambda q_table, **kwargs: {**(labels or {}), **final_analysis(q_table, **kwargs)},
        optimal_success_rate=optimal_success_rate(mdp).success_rate,
    )


def _observation_networks(observation_key: str):
    """The paper's networks (Fig. 7) for ``pixels`` ``[C, H, W]``, MLPs for a state vector."""
    from torchrl_lp.models import MCConvQNet, MLPQNet, PPOConvNet, PPOMLPNet

    def q_network(env: EnvBase) -> tuple[nn.Module, str]:
        shape = env.observation_spec[observation_key].shape
        if observation_key == "pixels":
            return MCConvQNet(
                num_actions=num_actions(env), in_channels=shape[-3], image_size=tuple(shape[-2:])
            ), observation_key
        return MLPQNet(in_features=shape[-1], num_actions=num_actions(env)), observation_key

    def ppo_network(env: EnvBase) -> tuple[nn.Module, str]:
        shape = env.observation_spec[observation_key].shape
        if observation_key == "pixels":
            return PPOConvNet(
                num_actions=num_actions(env), in_channels=shape[-3], image_size=tuple(shape[-2:])
            ), observation_key
        return PPOMLPNet(in_features=shape[-1], num_actions=num_actions(env)), observation_key

    return q_network, ppo_network


def _engine_task(
    name: str,
    make_engine_env: Callable[..., EnvBase],
    *,
    metric: SimilarityMetric,
    max_steps: int,
    observation_key: str,
    env_kwargs: dict[str, Any] | None,
    eval_env_kwargs: dict[str, Any] | None,
) -> Task:
    """A task over a batched engine env (``BatchedDoomEnv`` / ``BatchedGraspEnv``: ``num_envs`` engines in this
    process, no worker processes). ``eval_env_kwargs`` update ``env_kwargs`` for evaluation (e.g. train from random
    starts, evaluate from the fixed one)."""
    env_kwargs = dict(env_kwargs or {})

    def factory(kwargs: dict[str, Any]) -> Callable[[int, int | None], EnvBase]:
        def make_env(num_envs: int, seed: int | None) -> EnvBase:
            env = make_engine_env(num_envs=num_envs, seed=seed, max_steps=max_steps, **kwargs)
            return TransformedEnv(env, StepCounter())

        return make_env

    q_network, ppo_network = _observation_networks(observation_key)
    return Task(
        name=name,
        make_env=factory(env_kwargs),
        max_steps=max_steps,
        metric=metric,
        q_network=q_network,
        ppo_network=ppo_network,
        make_eval_env=factory({**env_kwargs, **eval_env_kwargs}) if eval_env_kwargs else None,
    )


def doom_task(
    *,
    metric: SimilarityMetric,
    max_steps: int,
    observation_key: str = "pixels",
    env_kwargs: dict[str, Any] | None = None,
    eval_env_kwargs: dict[str, Any] | None = None,
) -> Task:
    from torchrl_lp.envs.doom import BatchedDoomEnv

    return _engine_task(
        "doom",
        BatchedDoomEnv,
        metric=metric,
        max_steps=max_steps,
        observation_key=observation_key,
        env_kwargs=env_kwargs,
        eval_env_kwargs=eval_env_kwargs,
    )


def grasp_task(
    *,
    metric: SimilarityMetric,
    max_steps: int,
    observation_key: str = "pixels",
    env_kwargs: dict[str, Any] | None = None,
    eval_env_kwargs: dict[str, Any] | None = None,
) -> Task:
    from torchrl_lp.envs.grasp import BatchedGraspEnv

    return _engine_task(
        "grasp",
        BatchedGraspEnv,
        metric=metric,
        max_steps=max_steps,
        observation_key=observation_key,
        env_kwargs=env_kwargs,
        eval_env_kwargs=eval_env_kwargs,
    )


def env_task(
    name: str,
    *,
    make_env: Callable[[int, int | None], EnvBase],
    metric: SimilarityMetric,
    max_steps: int,
    observation_key: str = "observation",
) -> Task:
    """The task of a user's env, from its factory: what ``make_env`` in an env config's ``kwargs`` builds.

    Args:
        name: the env's name in configs and results.

    Keyword Args:
        make_env: ``(num_envs, seed) -> EnvBase`` with ``batch_size=[num_envs]``, a categorical ``action`` and a bool
            ``success`` key (True on the step that succeeds). A ``StepCounter(max_steps)`` is appended when the env has
            no ``step_count``, so every episode ends within ``max_steps`` steps (a truncation is a failure).
        metric: the loop mask's similarity metric.
        max_steps: the episode step limit.
        observation_key: the policy's input: ``pixels`` ``[C, H, W]`` (the paper's conv nets) or a float vector (MLPs).

    Examples:
        >>> from torchrl_lp.envs import SlipCliffEnv
        >>> from torchrl_lp.transforms import ExactMatch
        >>> task = env_task("corridor", make_env=lambda n, seed: SlipCliffEnv(batch_size=[n], seed=seed),
        ...                 metric=ExactMatch("position"), max_steps=30, observation_key="observation_onehot")
        >>> task.make_env(2, 0).rollout(3, break_when_any_done=False)["observation_onehot"].shape
        torch.Size([2, 3, 30])
    """
    if not callable(make_env):
        raise TypeError(FACTORY_ERR.format(value=make_env))

    def checked_env(num_envs: int, seed: int | None) -> EnvBase:
        env = make_env(num_envs, seed)
        if "step_count" not in env.observation_spec.keys(True):
            env = (
                env.append_transform(StepCounter(max_steps))
                if hasattr(env, "append_transform")
                else TransformedEnv(env, StepCounter(max_steps))
            )
        keys = env.observation_spec.keys(True)
        for key in (observation_key, "success"):
            if key not in keys:
                raise KeyError(MISSING_KEY_ERR.format(name=name, key=key, keys=sorted(map(str, keys))))
        return env

    q_network, ppo_network = _observation_networks(observation_key)
    return Task(
        name=name,
        make_env=checked_env,
        max_steps=max_steps,
        metric=metric,
        q_network=q_network,
        ppo_network=ppo_network,
    )


TASKS: dict[str, Callable[..., Task]] = {
    "cliff": cliff_task,
    "doom": doom_task,
    "frozenlake": frozenlake_task,
    "grasp": grasp_task,
}


def make_task(name: str, **kwargs) -> Task:
    """The task of env ``name`` built with its config's keyword arguments: a built-in env (:data:`TASKS`), or a user's
    env whose ``kwargs`` name its factory, ``make_env: {_target_: ..., _partial_: true}`` (see :func:`env_task`)."""
    if "make_env" in kwargs:
        make_env = kwargs.pop("make_env")
        return env_task(name, make_env=instantiate(make_env) if isinstance(make_env, Mapping) else make_env, **kwargs)
    if name not in TASKS:
        raise ValueError(UNKNOWN_TASK_ERR.format(name=name, choices=sorted(TASKS)))
    return TASKS[name](**kwargs)

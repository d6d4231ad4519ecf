"""Tasks: what the training loop needs from an env (its factory, loop-mask metric and models), by env name.

A task knows nothing about algorithms beyond which network shape fits its observations; the algorithms know nothing
about envs beyond the :class:`Task` fields. Adding an env means adding a factory here and a config in
``recipes/conf/env/``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from torch import nn
from torchrl.envs import EnvBase, StepCounter, TransformedEnv

from torchrl_lp.transforms import SimilarityMetric

__all__ = ["Task", "TASKS", "make_task"]

UNKNOWN_TASK_ERR = "Unknown env {name!r}; choose one of {choices}."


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
        optimal_success_rate: the exact optimum where it is known (the cliff), else None.
        layout: the cliff's ASCII map (for its exact analysis and plots), else None.
        p_slip: the cliff's slip probability, else None.
        make_eval_env: like ``make_env``, for evaluation where it must differ from training (the grasp env trains from
            random starts but is evaluated from its fixed start); None: ``make_env``.
    """

    name: str
    make_env: Callable[[int, int | None], EnvBase]
    max_steps: int
    metric: SimilarityMetric
    q_network: Callable[[EnvBase], tuple[nn.Module, str]]
    ppo_network: Callable[[EnvBase], tuple[nn.Module, str]]
    tabular: bool = False
    optimal_success_rate: float | None = None
    layout: str | None = None
    p_slip: float | None = None
    make_eval_env: Callable[[int, int | None], EnvBase] | None = None

    def eval_env(self, num_envs: int, seed: int | None) -> EnvBase:
        return (self.make_eval_env or self.make_env)(num_envs, seed)


def num_actions(env: EnvBase) -> int:
    return int(env.action_spec_unbatched.space.n)


def cliff_task(*, metric: SimilarityMetric, layout: str | None = None, p_slip: float = 0.1, max_steps: int = 30) -> Task:
    from torchrl_lp.analysis import optimal_success_rate
    from torchrl_lp.envs.cliff import DEFAULT_LAYOUT, SlipCliffEnv
    from torchrl_lp.models import PPOMLPNet, QTable

    layout = DEFAULT_LAYOUT if layout is None else layout

    def make_env(num_envs: int, seed: int | None) -> EnvBase:
        return SlipCliffEnv(layout, p_slip=p_slip, max_steps=max_steps, batch_size=[num_envs], seed=seed)

    def q_network(env: EnvBase) -> tuple[nn.Module, str]:
        cells = env.observation_spec["observation_onehot"].shape[-1]
        return QTable(num_states=cells, num_actions=num_actions(env)), "observation"

    def ppo_network(env: EnvBase) -> tuple[nn.Module, str]:
        cells = env.observation_spec["observation_onehot"].shape[-1]
        return PPOMLPNet(in_features=cells, num_actions=num_actions(env)), "observation_onehot"

    return Task(
        name="cliff",
        make_env=make_env,
        max_steps=max_steps,
        metric=metric,
        q_network=q_network,
        ppo_network=ppo_network,
        tabular=True,
        optimal_success_rate=optimal_success_rate(layout, p_slip=p_slip, max_steps=max_steps).success_rate,
        layout=layout,
        p_slip=p_slip,
    )


def _observation_networks(observation_key: str):
    """The paper's networks (Fig. 7) for ``pixels`` ``[C, H, W]``, MLPs for a state vector."""
    from torchrl_lp.models import MCConvQNet, MLPQNet, PPOConvNet, PPOMLPNet

    def q_network(env: EnvBase) -> tuple[nn.Module, str]:
        shape = env.observation_spec[observation_key].shape
        if observation_key == "pixels":
            return MCConvQNet(num_actions=num_actions(env), in_channels=shape[-3], image_size=tuple(shape[-2:])), observation_key
        return MLPQNet(in_features=shape[-1], num_actions=num_actions(env)), observation_key

    def ppo_network(env: EnvBase) -> tuple[nn.Module, str]:
        shape = env.observation_spec[observation_key].shape
        if observation_key == "pixels":
            return PPOConvNet(num_actions=num_actions(env), in_channels=shape[-3], image_size=tuple(shape[-2:])), observation_key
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


def doom_task(*, metric: SimilarityMetric, max_steps: int, observation_key: str = "pixels", env_kwargs: dict[str, Any] | None = None,
              eval_env_kwargs: dict[str, Any] | None = None) -> Task:
    from torchrl_lp.envs.doom import BatchedDoomEnv

    return _engine_task("doom", BatchedDoomEnv, metric=metric, max_steps=max_steps, observation_key=observation_key,
                        env_kwargs=env_kwargs, eval_env_kwargs=eval_env_kwargs)


def grasp_task(*, metric: SimilarityMetric, max_steps: int, observation_key: str = "pixels", env_kwargs: dict[str, Any] | None = None,
               eval_env_kwargs: dict[str, Any] | None = None) -> Task:
    from torchrl_lp.envs.grasp import BatchedGraspEnv

    return _engine_task("grasp", BatchedGraspEnv, metric=metric, max_steps=max_steps, observation_key=observation_key,
                        env_kwargs=env_kwargs, eval_env_kwargs=eval_env_kwargs)


TASKS: dict[str, Callable[..., Task]] = {"cliff": cliff_task, "doom": doom_task, "grasp": grasp_task}


def make_task(name: str, **kwargs) -> Task:
    """The task of env ``name`` (``cliff``, ``doom``, ``grasp``) built with the config's keyword arguments."""
    if name not in TASKS:
        raise ValueError(UNKNOWN_TASK_ERR.format(name=name, choices=sorted(TASKS)))
    return TASKS[name](**kwargs)

"""The baselines and LP variants of the success-rate study, as changes to a :class:`Task` and to collected episodes.

Each is an ``algo`` key, off by default (the plain algorithm and the paper's LP are unchanged unless a key is set):

- ``time_aware`` (Pardo et al. 2018): the remaining steps are part of the input: a table axis for a Q-table
  (:class:`~torchrl_lp.transforms.TimeIndexedState`), one more channel / feature for a network
  (:class:`~torchrl_lp.transforms.RemainingStepsFeature`). At gamma 1 the value of (state, steps left) is a success
  probability under the step limit, which a time-blind table can only average, so a loop looks free to it.
- ``living_penalty``: a constant cost per step (:class:`~torchrl_lp.transforms.LivingPenalty`), the textbook push
  towards short episodes.
- ``revisit_penalty``: a cost on every transition into a state already visited in the episode, by the loop mask's own
  metric (:class:`~torchrl_lp.transforms.RevisitPenalty`): the reward-shaping counterpart of LP.
- ``loop_mask_actions: greedy``: LP masks only loops made entirely of greedy actions
  (:class:`~torchrl_lp.transforms.GreedyLoops`). With every loop masked, LP's target estimates a loop-free success
  under the exploring policy, which charges a route for each exploratory detour on it (more on a longer route).
- ``epsilon_decay_episodes`` (in :class:`~torchrl_lp.training.algorithms.ValueLearner`): epsilon falls linearly to 0
  over that many training episodes, so the exploring policy that LP's target is measured under becomes the greedy one.

Why these (shared/notes/study.md, a literal Algorithm 1 on the cliff, epsilon 0.3, 1000 episodes, 10 seeds): QL-LP
ends on the risky route on 10 of 10 seeds (0.656) while the safe route succeeds with probability 1; a time-indexed
table reaches 0.997 at 10000 episodes; masking only greedy loops gives 0.734, decaying epsilon 0.726. The last two
test the hypothesis that LP's penalty on exploratory detours, not its penalty on cycling, keeps the long route
unattractive; the time-aware row tests whether the finite-horizon value is what makes it learnable. On doom the
scripted detour loses 22 % of its steps to the cell metric's mask against 8 % for the short route, all of it turns
in place (``benchmarks/doom_loop_metric.py``): :class:`~torchrl_lp.transforms.GridCellRevisits` masks 0 % of both.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from tensordict import TensorDictBase
from torchrl.envs import Compose, EnvBase, TransformedEnv

from torchrl_lp.models import QTable
from torchrl_lp.training.configs import AlgoConfig, ValueConfig
from torchrl_lp.training.tasks import Task
from torchrl_lp.transforms import (
    GreedyLoops,
    KeyedMetric,
    LivingPenalty,
    RemainingStepsFeature,
    RevisitPenalty,
    TimeIndexedState,
)

__all__ = ["TIME_INDEXED_KEY", "apply_variants", "episode_shaping"]

TIME_INDEXED_KEY = "observation_time"
KEYED_ERR = "algo.{name} needs a keyed similarity metric (env.metric), got {metric}."


def _append_transform(env: EnvBase, transform) -> EnvBase:
    return env.append_transform(transform) if isinstance(env, TransformedEnv) else TransformedEnv(env, transform)


def _time_aware(task: Task) -> Task:
    """``task`` with the remaining steps in every model input (see the module docstring)."""
    inputs: dict[str, object] = {}  # the keys each network reads, found once on the first env

    def with_time(make_env: Callable[[int, int | None], EnvBase]) -> Callable[[int, int | None], EnvBase]:
        def make(num_envs: int, seed: int | None) -> EnvBase:
            env = make_env(num_envs, seed)
            if not inputs:
                for family, build in (("q", task.q_network), ("ppo", task.ppo_network)):
                    net, key = build(env)
                    inputs[family] = (isinstance(net, QTable), key, len(env.observation_spec_unbatched[key].shape))
            tables = {key for table, key, _ in inputs.values() if table}
            features = {(key, ndim) for table, key, ndim in inputs.values() if not table}
            transforms = [
                TimeIndexedState(max_steps=task.max_steps, in_key=key, out_key=TIME_INDEXED_KEY) for key in tables
            ]
            transforms += [
                RemainingStepsFeature(max_steps=task.max_steps, in_keys=[key], dim=-3 if ndim >= 3 else -1)
                for key, ndim in features
            ]
            return _append_transform(env, Compose(*transforms))

        return make

    def q_network(env: EnvBase):
        net, key = task.q_network(env)
        if isinstance(net, QTable):  # one row per (state, steps left)
            return QTable(
                num_states=int(env.observation_spec[TIME_INDEXED_KEY].space.n), num_actions=net.table.shape[1]
            ), TIME_INDEXED_KEY
        return net, key

    make_eval_env = task.make_eval_env
    return dataclasses.replace(
        task,
        make_env=with_time(task.make_env),
        q_network=q_network,
        make_eval_env=None if make_eval_env is None else with_time(make_eval_env),
    )


def apply_variants(task: Task, config: AlgoConfig) -> Task:
    """``task`` with the ``algo`` variants that change the env or the loop metric (``loop_mask_actions``: a
    :class:`~torchrl_lp.training.configs.ValueConfig`'s, epsilon-greedy exploration's; PPO samples its actions)."""
    if isinstance(config, ValueConfig) and config.loop_mask_actions == "greedy":
        if not isinstance(task.metric, KeyedMetric):
            raise ValueError(KEYED_ERR.format(name="loop_mask_actions=greedy", metric=type(task.metric).__name__))
        task = dataclasses.replace(task, metric=GreedyLoops(task.metric))
    return _time_aware(task) if config.time_aware else task


def episode_shaping(task: Task, config: AlgoConfig) -> Callable[[TensorDictBase], TensorDictBase]:
    """The reward costs of ``config`` (living, revisit), applied to collected whole episodes; the identity if none.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_lp.training import QLConfig, make_task
        >>> from torchrl_lp.transforms import ExactMatch
        >>> task = make_task("cliff", metric=ExactMatch("observation"))
        >>> config = QLConfig(living_penalty=0.01, revisit_penalty=0.1)
        >>> episode = TensorDict(
        ...     {
        ...         "observation": torch.tensor([18, 12, 18]),
        ...         ("next", "reward"): torch.tensor([[0.0], [0.0], [1.0]]),
        ...         ("next", "done"): torch.tensor([[False], [False], [True]]),
        ...     },
        ...     [3],
        ... )
        >>> episode_shaping(task, config)(episode)["next", "reward"].squeeze(-1)  # 12 -> 18 returns to the start
        tensor([-0.0100, -0.1100,  0.9900])
    """
    transforms = []
    if config.living_penalty:
        transforms.append(LivingPenalty(cost=config.living_penalty))
    if config.revisit_penalty:
        if not isinstance(task.metric, KeyedMetric):
            raise ValueError(KEYED_ERR.format(name="revisit_penalty", metric=type(task.metric).__name__))
        transforms.append(RevisitPenalty(task.metric, cost=config.revisit_penalty))
    if not transforms:
        return lambda episodes: episodes
    return Compose(*transforms)

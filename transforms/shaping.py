"""The two obvious alternatives to LP as reward transforms: a living penalty and an episodic revisit (novelty) penalty.

Both subtract a cost from the reward, so the value of a state is no longer its success probability; what they are
for is comparison: LP zeroes the targets of loop steps, these make every step (living) or every return to a visited
state (revisit) cost something. The functional core (:func:`revisited_steps`, :func:`revisit_penalty`) works on rows
``[*B, T]`` delimited by ``done``, like :func:`~torchrl_lp.transforms.functional.loop_mask`.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs import Transform

from .functional import episode_ids
from .similarity import KeyedMetric, _unique_row_keys, as_nested_key

__all__ = ["LivingPenalty", "RevisitPenalty", "revisited_steps", "revisit_penalty"]

COST_ERR = "{name}: cost must be a finite number >= 0, got {cost!r}."


def _check_cost(name: str, cost: float) -> float:
    if isinstance(cost, bool) or not isinstance(cost, (int, float)) or not cost >= 0 or cost == float("inf"):
        raise ValueError(COST_ERR.format(name=name, cost=cost))
    return float(cost)


def revisited_steps(state_keys: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
    """True at every step whose state (by key) already occurred earlier in its episode.

    Examples:
        >>> import torch
        >>> revisited_steps(torch.tensor([3, 5, 3, 3, 5]), torch.tensor([False, False, True, False, True]))
        tensor([False, False,  True, False, False])
    """
    flat = state_keys.reshape(-1)
    if flat.numel() == 0:
        return torch.zeros(state_keys.shape, dtype=torch.bool, device=state_keys.device)
    groups = _unique_row_keys(torch.stack([episode_ids(done).reshape(-1), flat], dim=1))
    steps = torch.arange(flat.numel(), device=flat.device)
    first = torch.full((int(groups.max()) + 1,), flat.numel(), device=flat.device).scatter_reduce(
        0, groups, steps, "amin"
    )
    return (steps != first[groups]).reshape(state_keys.shape)


def revisit_penalty(state_keys: torch.Tensor, done: torch.Tensor, cost: float) -> torch.Tensor:
    """The cost charged to each transition ``t`` whose next state ``s_{t+1}`` is a revisit within the episode.

    ``s_{t+1}`` is the state of step ``t + 1`` of the same episode; the last transition of an episode, whose next state
    ends it, is never charged.

    Examples:
        >>> import torch
        >>> revisit_penalty(torch.tensor([0, 1, 0, 2]), torch.tensor([False, False, False, True]), 0.1)
        tensor([0.0000, 0.1000, 0.0000, 0.0000])
    """
    revisits = revisited_steps(state_keys, done).reshape(-1)
    charged = torch.zeros_like(revisits)
    charged[:-1] = revisits[1:]  # the first step of an episode is never a revisit, so no charge crosses episodes
    return (charged.to(torch.float32) * cost).reshape(state_keys.shape)


class _RewardCost(Transform):
    """Subtracts a per-transition cost from ``("next", reward_key)``; subclasses say what each transition costs."""

    def __init__(self, name: str, cost: float, reward_key: NestedKey):
        self.cost = _check_cost(name, cost)
        self.reward_key = as_nested_key(reward_key)
        super().__init__(in_keys=[self.reward_key], out_keys=[self.reward_key])

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        old = reward_spec[self.reward_key]
        reward_spec[self.reward_key] = Unbounded(shape=old.shape, dtype=old.dtype, device=old.device)
        return reward_spec


class LivingPenalty(_RewardCost):
    """A constant cost per step: ``reward - cost`` on every transition.

    Works inside an env (online) and on collected transitions (``forward``, offline). At gamma 1 an episode's return
    becomes ``success - cost * length``: shorter routes are preferred, whatever their risk.

    Keyword Args:
        cost (float): the cost per step, >= 0.
        reward_key (NestedKey): the reward entry. Default ``"reward"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({("next", "reward"): torch.tensor([[0.0], [1.0]])}, [2])
        >>> LivingPenalty(cost=0.01)(td)["next", "reward"].squeeze(-1)
        tensor([-0.0100,  0.9900])
    """

    def __init__(self, *, cost: float, reward_key: NestedKey = "reward"):
        super().__init__(type(self).__name__, cost, reward_key)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict.set(self.reward_key, next_tensordict.get(self.reward_key) - self.cost)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._call(tensordict.get("next"))
        return tensordict


class RevisitPenalty(_RewardCost):
    """An episodic count penalty: ``cost`` on every transition into a state already visited in the episode.

    "Visited" is decided by the same keyed similarity metric as the loop mask, so this is the reward-shaping
    counterpart of LP: LP zeroes the targets inside a loop, this charges the step that closes it (and every later
    return). It needs whole episodes (past steps decide), so it works on collected data only (``forward``), never
    inside an env.

    Args:
        metric (KeyedMetric): when two states are the same.

    Keyword Args:
        cost (float): the cost per revisit, >= 0.
        reward_key (NestedKey): the reward entry. Default ``"reward"``.
        done_key (NestedKey): the episode-end flag. Default ``("next", "done")``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_lp.transforms import ExactMatch
        >>> td = TensorDict({"observation": torch.tensor([0, 1, 0, 2]), ("next", "reward"): torch.zeros(4, 1),
        ...                  ("next", "done"): torch.tensor([[False], [False], [False], [True]])}, [4])
        >>> RevisitPenalty(ExactMatch("observation"), cost=0.1)(td)["next", "reward"].squeeze(-1)
        tensor([ 0.0000, -0.1000,  0.0000,  0.0000])
    """

    METRIC_ERR = "RevisitPenalty needs a KeyedMetric (state keys), got {metric}."
    ENV_ERR = "RevisitPenalty needs whole episodes: apply it to collected data (forward), not inside an env."

    def __init__(
        self,
        metric: KeyedMetric,
        *,
        cost: float,
        reward_key: NestedKey = "reward",
        done_key: NestedKey = ("next", "done"),
    ):
        if not isinstance(metric, KeyedMetric):
            raise TypeError(self.METRIC_ERR.format(metric=type(metric).__name__))
        super().__init__(type(self).__name__, cost, reward_key)
        self.metric = metric
        self.done_key = as_nested_key(done_key)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise ValueError(self.ENV_ERR)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        reward_key = ("next", *((self.reward_key,) if isinstance(self.reward_key, str) else self.reward_key))
        reward = tensordict.get(reward_key)
        done = tensordict.get(self.done_key).reshape(tensordict.shape)
        penalty = revisit_penalty(self.metric.keys(tensordict), done, self.cost)
        tensordict.set(reward_key, reward - penalty.reshape(reward.shape).to(reward.dtype))
        return tensordict

"""Exploration with an epsilon drawn once per episode (QL: a fixed 0.3; MC: uniform in [0, 0.5], the paper's Table
3)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.envs.utils import ExplorationType, exploration_type

from torchrl_lp.transforms.time_aware import STEP_COUNT_MISSING_ERR

__all__ = ["EpisodeEpsilonGreedy"]


class EpisodeEpsilonGreedy(TensorDictModuleBase):
    """Epsilon-greedy over ``num_actions`` categorical actions, with epsilon drawn from U[low, high] at each episode
    start.

    Put it after a greedy ``QValueActor`` in a ``TensorDictSequential``. An episode starts where ``step_count`` is 0;
    each env of a batch keeps its own epsilon until its episode ends. With ``low == high`` this is plain epsilon-greedy.
    The greedy action breaks ties between equal ``action_value`` entries at random (a zero-initialised Q-table then
    starts as a random walk instead of always taking action 0).
    Under ``ExplorationType.DETERMINISTIC`` (evaluation) it leaves the greedy action alone. Randomness comes from the
    global torch RNG, so a seeded run is reproducible.

    Args:
        num_actions (int): the number of categorical actions.

    Keyword Args:
        low (float), high (float): the range of epsilon, ``0 <= low <= high <= 1``.
        action_key (NestedKey): the greedy action to perturb. Default ``"action"``.
        action_value_key (NestedKey): the Q-values the greedy action came from (for tie-breaking; optional).
            Default ``"action_value"``.
        step_count_key (NestedKey): the env's step counter (``StepCounter``). Default ``"step_count"``.
        explored_key (NestedKey): where it writes whether each action was the random one (bool, read by
            :class:`~torchrl_lp.transforms.GreedyLoops`). Default ``"explored"``.

    Attributes:
        scale (float): multiplies every drawn epsilon (1.0; a learner lowers it for a decaying schedule).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> explore = EpisodeEpsilonGreedy(4, low=1.0, high=1.0)  # always random
        >>> td = TensorDict({"action": torch.zeros(1000, dtype=torch.long), "step_count": torch.zeros(1000, 1)}, [1000])
        >>> sorted(explore(td)["action"].unique().tolist())
        [0, 1, 2, 3]
    """

    RANGE_ERR = "EpisodeEpsilonGreedy: need 0 <= low <= high <= 1, got low={low}, high={high}."

    def __init__(
        self,
        num_actions: int,
        *,
        low: float,
        high: float,
        action_key: NestedKey = "action",
        action_value_key: NestedKey = "action_value",
        step_count_key: NestedKey = "step_count",
        explored_key: NestedKey = "explored",
    ):
        super().__init__()
        if not 0.0 <= low <= high <= 1.0:
            raise ValueError(self.RANGE_ERR.format(low=low, high=high))
        self.num_actions = num_actions
        self.low, self.high = float(low), float(high)
        self.action_key, self.action_value_key, self.step_count_key = action_key, action_value_key, step_count_key
        self.explored_key = explored_key
        self.in_keys = [action_key, step_count_key]
        self.out_keys = [action_key, explored_key]
        self.epsilon: torch.Tensor | None = None
        self.scale = 1.0

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() == ExplorationType.DETERMINISTIC:
            return tensordict
        step_count = tensordict.get(self.step_count_key, None)
        if step_count is None:
            raise KeyError(STEP_COUNT_MISSING_ERR.format(name=type(self).__name__, key=self.step_count_key))
        action = tensordict.get(self.action_key)
        action_values = tensordict.get(self.action_value_key, None)
        device = action.device  # the policy's (the ``device`` config key); on the CPU the same draws as before
        if action_values is not None:
            ties = action_values == action_values.max(dim=-1, keepdim=True).values
            action = (torch.rand(ties.shape, device=device) * ties).argmax(dim=-1)
        starts = step_count.reshape(action.shape) == 0
        if self.epsilon is None or self.epsilon.shape != action.shape or self.epsilon.device != device:
            self.epsilon = torch.empty(action.shape, device=device)
            starts = torch.ones_like(starts)
        self.epsilon = torch.where(
            starts, torch.empty(action.shape, device=device).uniform_(self.low, self.high), self.epsilon
        )
        explore = torch.rand(action.shape, device=device) < self.epsilon * self.scale
        random_action = torch.randint(0, self.num_actions, action.shape, device=device)
        tensordict.set(self.explored_key, explore)
        return tensordict.set(self.action_key, torch.where(explore, random_action, action))

"""Time-aware inputs (Pardo et al. 2018, "Time Limits in Reinforcement Learning"): the remaining steps as part of the
state.

Under a step limit the success probability of a state depends on the steps left, so at gamma 1 a value learner whose
input lacks them averages over every time of visit (and a loop costs nothing it can see). Two ways in:

- :class:`TimeIndexedState`: for tables, a new integer state ``cell * (max_steps + 1) + remaining`` (a table axis);
- :class:`RemainingStepsFeature`: for networks, the fraction of steps left appended to an observation, as one more
  image channel or one more vector feature.

Both read the env's ``step_count`` (a :class:`~torchrl.envs.StepCounter` or the env's own) and run online, inside the
env.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import Transform

from .similarity import as_nested_key

__all__ = ["RemainingStepsFeature", "TimeIndexedState", "remaining_steps"]

# Every reader of step_count says this one sentence: the time-aware transforms and the exploration modules.
STEP_COUNT_MISSING_ERR = (
    "{name}: the env emits no {key!r}; add a StepCounter transform to the env (ahead of any transform that reads it)."
)
RANGE_ERR = "{name}: step_count must lie in [0, {max_steps}], got values from {low} to {high}."


def remaining_steps(step_count: torch.Tensor, max_steps: int) -> torch.Tensor:
    """``max_steps - step_count`` (int64), the actions left before truncation.

    Examples:
        >>> import torch
        >>> remaining_steps(torch.tensor([[0], [29]]), 30).squeeze(-1)
        tensor([30,  1])
    """
    if step_count.numel() and (step_count.min() < 0 or step_count.max() > max_steps):
        raise ValueError(
            RANGE_ERR.format(
                name="remaining_steps", max_steps=max_steps, low=int(step_count.min()), high=int(step_count.max())
            )
        )
    return max_steps - step_count.to(torch.int64)


class _TimeTransform(Transform):
    MAX_STEPS_ERR = "{name}: max_steps must be a positive integer, got {max_steps!r}."

    def __init__(self, max_steps: int, step_count_key: NestedKey, in_keys, out_keys):
        if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
            raise ValueError(self.MAX_STEPS_ERR.format(name=type(self).__name__, max_steps=max_steps))
        self.max_steps = max_steps
        self.step_count_key = as_nested_key(step_count_key)
        super().__init__(in_keys=[*in_keys, self.step_count_key], out_keys=out_keys)

    def _remaining(self, tensordict: TensorDictBase) -> torch.Tensor:
        step_count = tensordict.get(self.step_count_key, None)
        if step_count is None:
            raise KeyError(STEP_COUNT_MISSING_ERR.format(name=type(self).__name__, key=self.step_count_key))
        return remaining_steps(step_count, self.max_steps)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)


class TimeIndexedState(_TimeTransform):
    """Writes ``out_key = state * (max_steps + 1) + remaining_steps``: a table indexed by (state, steps left).

    Keyword Args:
        max_steps (int): the env's step limit.
        in_key (NestedKey): the integer state (a cell index). Default ``"observation"``.
        out_key (NestedKey): the time-indexed state. Default ``"observation_time"``.
        step_count_key (NestedKey): the env's step counter. Default ``"step_count"``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_lp.envs import SlipCliffEnv
        >>> env = TransformedEnv(SlipCliffEnv(batch_size=[2]), TimeIndexedState(max_steps=30))
        >>> env.reset()["observation_time"].tolist()  # the start cell 18, 30 steps left: 18 * 31 + 30
        [588, 588]
        >>> env.observation_spec["observation_time"].space.n
        930
    """

    def __init__(
        self,
        *,
        max_steps: int,
        in_key: NestedKey = "observation",
        out_key: NestedKey = "observation_time",
        step_count_key: NestedKey = "step_count",
    ):
        super().__init__(max_steps, step_count_key, [as_nested_key(in_key)], [as_nested_key(out_key)])

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        state = next_tensordict.get(self.in_keys[0])
        remaining = self._remaining(next_tensordict).reshape(state.shape)
        return next_tensordict.set(self.out_keys[0], state.to(torch.int64) * (self.max_steps + 1) + remaining)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        state = observation_spec[self.in_keys[0]]
        observation_spec[self.out_keys[0]] = Categorical(
            state.space.n * (self.max_steps + 1), shape=state.shape, dtype=torch.int64, device=state.device
        )
        return observation_spec


class RemainingStepsFeature(_TimeTransform):
    """Appends ``remaining_steps / max_steps`` to observations, in place, along ``dim``.

    An image ``[C, H, W]`` (``dim=-3``) gets one more channel filled with the fraction (scaled to 0-255 for uint8
    images, which the networks divide by 255); a vector ``[F]`` (``dim=-1``) one more feature.

    Keyword Args:
        max_steps (int): the env's step limit.
        in_keys (sequence of NestedKey): the observations to extend (those the networks read, never the loop metric's).
        dim (int): the feature dimension, -3 for channels-first images, -1 for vectors. Default -1.
        step_count_key (NestedKey): the env's step counter. Default ``"step_count"``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_lp.envs import SlipCliffEnv
        >>> env = TransformedEnv(
        ...     SlipCliffEnv(batch_size=[2]), RemainingStepsFeature(max_steps=30, in_keys=["observation_onehot"])
        ... )
        >>> env.reset()["observation_onehot"].shape, env.observation_spec["observation_onehot"].shape
        (torch.Size([2, 31]), torch.Size([2, 31]))
    """

    def __init__(
        self, *, max_steps: int, in_keys: Sequence[NestedKey], dim: int = -1, step_count_key: NestedKey = "step_count"
    ):
        keys = [as_nested_key(key) for key in in_keys]
        super().__init__(max_steps, step_count_key, keys, keys)
        self.dim = dim

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        fraction = self._remaining(next_tensordict).to(torch.float32) / self.max_steps
        for key in self.out_keys:
            value = next_tensordict.get(key)
            shape = list(value.shape)
            shape[self.dim] = 1
            lead = fraction.reshape(*value.shape[: value.ndim + self.dim], *([1] * -self.dim))
            feature = lead.expand(shape)
            if value.dtype == torch.uint8:
                feature = (feature * 255).round().to(torch.uint8)
            next_tensordict.set(key, torch.cat([value, feature.to(value.dtype)], dim=self.dim))
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for key in self.out_keys:
            old = observation_spec[key]
            shape = list(old.shape)
            shape[self.dim] += 1
            if isinstance(old, Bounded):
                low, high = old.space.low.min(), old.space.high.max()
                observation_spec[key] = Bounded(
                    low=low.item(), high=max(high.item(), 1.0), shape=shape, dtype=old.dtype, device=old.device
                )
            else:
                observation_spec[key] = Unbounded(shape=shape, dtype=old.dtype, device=old.device)
        return observation_spec

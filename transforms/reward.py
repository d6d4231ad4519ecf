"""The success-rate reward: 1 exactly on steps that end in a goal state, 0 otherwise (the paper's Theorem 1)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.data import Bounded, Composite
from torchrl.envs import Transform

__all__ = ["BinarySuccessReward"]


class BinarySuccessReward(Transform):
    """An env transform that replaces the reward by ``success`` as 0.0 / 1.0.

    With this reward and gamma = 1, the value of a state is its success probability. The env must emit a bool
    ``success_key`` (True exactly on the step that reaches the goal) in its observation spec.

    Keyword Args:
        success_key (NestedKey): the env's success flag. Default ``"success"``.
        reward_key (NestedKey): the reward entry that is overwritten. Default ``"reward"``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_lp.envs import SlipCliffEnv
        >>> env = TransformedEnv(SlipCliffEnv(batch_size=[4]), BinarySuccessReward())
        >>> rollout = env.rollout(50)
        >>> bool(((rollout["next", "reward"] == 1) == rollout["next", "success"]).all())
        True
    """

    MISSING_ERR = (
        "BinarySuccessReward: the env emits no {key!r} entry; it needs a bool success flag in its observation spec."
    )
    SHAPE_ERR = (
        "BinarySuccessReward: {success_key!r} has shape {success_shape}, the reward {reward_key!r} has shape "
        "{reward_shape}."
    )

    def __init__(self, *, success_key: NestedKey = "success", reward_key: NestedKey = "reward"):
        self.success_key = unravel_key(success_key)
        self.reward_key = unravel_key(reward_key)
        super().__init__(in_keys=[self.success_key], out_keys=[self.reward_key])

    def _reward_from(self, success: torch.Tensor | None, reward_shape: torch.Size | None) -> torch.Tensor:
        if success is None:
            raise KeyError(self.MISSING_ERR.format(key=self.success_key))
        if reward_shape is not None and success.shape != reward_shape:
            raise ValueError(
                self.SHAPE_ERR.format(
                    success_key=self.success_key,
                    success_shape=tuple(success.shape),
                    reward_key=self.reward_key,
                    reward_shape=tuple(reward_shape),
                )
            )
        return success.to(torch.float32)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        reward = next_tensordict.get(self.reward_key, None)
        success = next_tensordict.get(self.success_key, None)
        return next_tensordict.set(
            self.reward_key, self._reward_from(success, None if reward is None else reward.shape)
        )

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Offline use on collected transitions: ``("next", reward) = ("next", success)``."""
        self._call(tensordict.get("next"))
        return tensordict

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        old = reward_spec[self.reward_key]
        reward_spec[self.reward_key] = Bounded(
            low=0.0, high=1.0, shape=old.shape, dtype=torch.float32, device=old.device
        )
        return reward_spec

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        if self.success_key not in observation_spec.keys(True):
            raise KeyError(self.MISSING_ERR.format(key=self.success_key))
        return observation_spec

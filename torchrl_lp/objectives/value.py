"""Returns and value estimators of the LP losses (as TorchRL's ``objectives/value/``): Monte-Carlo returns-to-go,
the loop-penalised TD(0) estimator (QL-LP's target) and the Monte-Carlo return estimator (MC-LP's).

In TorchRL indexing the reward of step ``k`` is ``("next", "reward")[k]``, so the MC target of step ``t`` is
``G_t * phi_t`` with ``G_t = sum_{k >= t, same episode} gamma^(k - t) * reward_k`` (the paper's
``sum_{k > t} gamma^(k - t - 1) r_k``). Episodes must be complete: truncated ones count as failures (no bootstrap).
The targets' arithmetic is :mod:`torchrl_lp.objectives.functional`'s, which the tabular engine calls too.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives.value import TD0Estimator, ValueEstimatorBase
from torchrl.objectives.value.functional import reward2go

from torchrl_lp.mdp.finite_mdp import GAMMA_ERR
from torchrl_lp.objectives.functional import loop_penalised_return, loop_penalised_td0_target
from torchrl_lp.objectives.loop_penalty import LOOP_MASK_KEY, LoopPenaltyEstimatorMixin

MISSING_TERMINAL_ERR = (
    "LoopPenaltyTD0Estimator needs {terminated!r} (or, without it, {done!r}) in the input tensordict; both are absent."
)


def check_gamma(gamma: float) -> float:
    """Returns ``gamma`` as a float if it lies in (0, 1], else raises ValueError."""
    if not 0.0 < float(gamma) <= 1.0:
        raise ValueError(GAMMA_ERR.format(gamma=gamma))
    return float(gamma)


RETURN_KEY = "return_to_go"
TRAJ_IDS_KEY = ("collector", "traj_ids")
VALID_KEY = ("collector", "mask")

INCOMPLETE_EPISODE_ERR = (
    "Monte-Carlo returns need complete episodes, but {count} episode(s) do not end with ('next', {done!r}) = True "
    "(at the end of the time dimension or where {traj_ids!r} changes). Collect whole episodes "
    "(Collector(..., trajs_per_batch=...)) or store the returns once per finished episode."
)
REWARD_SHAPE_ERR = (
    "Monte-Carlo returns need reward and done of shape [*batch, T, 1] or [N, 1], got {reward} and {done}."
)


def monte_carlo_returns(
    reward: torch.Tensor,
    done: torch.Tensor,
    *,
    gamma: float = 1.0,
    traj_ids: torch.Tensor | None = None,
    valid: torch.Tensor | None = None,
) -> torch.Tensor:
    """Discounted returns-to-go ``G_t = sum_{k >= t} gamma^(k-t) reward_k`` within each complete episode.

    Time is the last batch dim (dim -2 of ``reward``); an episode ends where ``done`` is True. Vectorised: a reverse
    cumulative sum for gamma = 1 (exact), TorchRL's :func:`~torchrl.objectives.value.functional.reward2go` for
    gamma < 1 (which drops discount factors below 1e-7).

    Args:
        reward: ``[*batch, T, 1]`` (or flat ``[N, 1]``) rewards, ``("next", "reward")``.
        done: bool, same shape, ``("next", "done")``.

    Keyword Args:
        gamma (float): discount in (0, 1]. Defaults to 1.0.
        traj_ids: optional ``[*batch, T]`` episode ids (``("collector", "traj_ids")``); an id change without ``done``
            is an incomplete episode.
        valid: optional ``[*batch, T]`` bool mask of real (not padded) steps (``("collector", "mask")``).

    Raises:
        ValueError: an episode is cut (its last step is not done), or the shapes are wrong.

    Examples:
        >>> reward = torch.tensor([[0.0], [1.0], [0.0], [0.0]])
        >>> done = torch.tensor([[False], [True], [False], [True]])
        >>> monte_carlo_returns(reward, done, gamma=0.5).squeeze(-1)
        tensor([0.5000, 1.0000, 0.0000, 0.0000])
    """
    gamma = check_gamma(gamma)
    if reward.ndim < 2 or reward.shape[-1] != 1 or done.shape != reward.shape:
        raise ValueError(REWARD_SHAPE_ERR.format(reward=tuple(reward.shape), done=tuple(done.shape)))
    done = done.squeeze(-1).bool()
    valid = torch.ones_like(done) if valid is None else valid.reshape(done.shape).bool()
    # A step closes its episode when the next one is padding, another episode, or past the end of the data.
    next_valid = torch.cat([valid[..., 1:], torch.zeros_like(valid[..., :1])], dim=-1)
    closes = valid & ~next_valid
    if traj_ids is not None:
        traj_ids = traj_ids.reshape(done.shape)
        changes = torch.zeros_like(done)
        changes[..., :-1] = traj_ids[..., 1:] != traj_ids[..., :-1]
        closes = closes | (valid & changes)
    cut = closes & ~done
    if cut.any():
        raise ValueError(INCOMPLETE_EPISODE_ERR.format(count=int(cut.sum()), done="done", traj_ids=TRAJ_IDS_KEY))
    if gamma == 1.0:
        returns = _undiscounted_returns(reward.squeeze(-1), done).unsqueeze(-1)
    else:
        returns = reward2go(reward, done.unsqueeze(-1), gamma, time_dim=-2)
    return torch.where(valid.unsqueeze(-1), returns, torch.zeros_like(returns))


def _undiscounted_returns(reward: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
    """gamma = 1 returns ``[*batch, T]`` as differences of one reverse cumulative sum: O(T), where TorchRL's
    ``reward2go`` convolves each episode with a kernel as long as the episode."""
    rewards = reward.double()  # exact sums of {0, 1} rewards far beyond float32's 2^24
    suffix = rewards.flip(-1).cumsum(-1).flip(-1)  # sum_{k >= t} reward_k over the whole row
    ends = done.clone()
    ends[..., -1] = True
    positions = torch.arange(done.shape[-1], device=done.device).expand_as(done)
    next_end = torch.where(ends, positions, done.shape[-1]).flip(-1).cummin(-1).values.flip(-1)
    after_episode = (suffix - rewards).gather(-1, next_end)  # sum of the rewards after t's episode ends
    return (suffix - after_episode).to(reward.dtype)


class LoopPenaltyTD0Estimator(LoopPenaltyEstimatorMixin, TD0Estimator):
    """TD(0) target multiplied by the loop mask phi on non-terminal transitions (Algorithm 1's ``y_t``).

    ``y_t = r_t`` where ``("next", "terminated")``; ``y_t = (r_t + gamma * V(s_{t+1})) * phi_t`` otherwise, truncated
    transitions included (they bootstrap, as in TorchRL). With ``loop_penalty=False`` it is TorchRL's TD(0) estimator.
    Only ``("next", "terminated")`` is read; ``("next", "done")`` stands in for it where it is absent.

    Keyword Args:
        gamma (float): discount, in (0, 1]. Defaults to 1.0 (the success rate).
        value_network: the value network TorchRL's TD(0) estimator calls on ``"next"``.
        loop_penalty (bool): multiply by phi. Defaults to True.
        loop_mask_key (NestedKey): the mask's key. Defaults to ``"loop_mask"``.
        **kwargs: passed on to :class:`~torchrl.objectives.value.TD0Estimator`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> est = LoopPenaltyTD0Estimator(gamma=1.0, value_network=None)
        >>> td = TensorDict({"loop_mask": torch.tensor([[True], [False]]),
        ...     "next": {"reward": torch.zeros(2, 1), "done": torch.zeros(2, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(2, 1, dtype=torch.bool)}}, [2])
        >>> est.value_estimate(td, next_value=torch.tensor([[0.5], [0.5]])).squeeze(-1)
        tensor([0.5000, 0.0000])
    """

    def __init__(
        self,
        *,
        gamma: float = 1.0,
        value_network,
        loop_penalty: bool = True,
        loop_mask_key: NestedKey = LOOP_MASK_KEY,
        **kwargs,
    ) -> None:
        super().__init__(gamma=check_gamma(gamma), value_network=value_network, **kwargs)
        self.loop_penalty = loop_penalty
        self.loop_mask_key = loop_mask_key

    def value_estimate(
        self,
        tensordict: TensorDictBase,
        target_params: TensorDictBase | None = None,
        next_value: torch.Tensor | None = None,
        **kwargs,
    ) -> torch.Tensor:
        # TorchRL's TD(0) reads done only as a stand-in for a missing terminated, and so do we.
        done_key, terminated_key = ("next", self.tensor_keys.done), ("next", self.tensor_keys.terminated)
        terminated = tensordict.get(terminated_key, None)
        if terminated is None:
            terminated = tensordict.get(done_key, None)
            if terminated is None:
                raise KeyError(MISSING_TERMINAL_ERR.format(terminated=terminated_key, done=done_key))
        target = super().value_estimate(tensordict, target_params=target_params, next_value=next_value, **kwargs)
        if not self.loop_penalty:
            return target
        return loop_penalised_td0_target(target, self.loop_mask(tensordict, like=target), terminated=terminated)


class MonteCarloReturnEstimator(LoopPenaltyEstimatorMixin, ValueEstimatorBase):
    """Value estimator whose target is the (loop-penalised) Monte-Carlo return: ``G_t * phi_t`` (Eq. 9).

    ``value_estimate`` uses the returns stored under ``return_key`` when the input has them (computed once, e.g. when
    whole episodes are added to a replay buffer) and computes them from the episodes otherwise. ``forward`` writes the
    unmasked returns under ``return_key`` and the masked target under ``value_target``.

    Keyword Args:
        gamma (float): discount in (0, 1]. Defaults to 1.0.
        loop_penalty (bool): multiply the return by phi. Defaults to True.
        loop_mask_key, return_key, traj_ids_key, valid_key (NestedKey): the mask phi, the stored returns
            (``"return_to_go"``), the episode ids (``("collector", "traj_ids")``), the padding mask
            (``("collector", "mask")``).

    Examples:
        >>> from tensordict import TensorDict
        >>> est = MonteCarloReturnEstimator(loop_penalty=False)
        >>> td = TensorDict({"next": {"reward": torch.tensor([[0.0], [1.0]]),
        ...                           "done": torch.tensor([[False], [True]])}}, [2])
        >>> est(td)["return_to_go"].squeeze(-1)
        tensor([1., 1.])
    """

    def __init__(
        self,
        *,
        gamma: float = 1.0,
        loop_penalty: bool = True,
        loop_mask_key: NestedKey = LOOP_MASK_KEY,
        return_key: NestedKey = RETURN_KEY,
        traj_ids_key: NestedKey = TRAJ_IDS_KEY,
        valid_key: NestedKey = VALID_KEY,
    ) -> None:
        super().__init__(value_network=None)
        self.gamma = check_gamma(gamma)
        self.loop_penalty = loop_penalty
        # TorchRL's estimator set_keys only accepts the keys declared on its own dataclass, hence plain attributes.
        self.loop_mask_key = loop_mask_key
        self.return_key = return_key
        self.traj_ids_key = traj_ids_key
        self.valid_key = valid_key

    def returns(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The unmasked returns-to-go: the stored ones if present, else computed from the episodes."""
        stored = tensordict.get(self.return_key, None)
        if stored is not None:
            return stored
        return monte_carlo_returns(
            tensordict.get(("next", self.tensor_keys.reward)),
            tensordict.get(("next", self.tensor_keys.done)),
            gamma=self.gamma,
            traj_ids=tensordict.get(self.traj_ids_key, None),
            valid=tensordict.get(self.valid_key, None),
        )

    def value_estimate(
        self,
        tensordict: TensorDictBase,
        target_params: TensorDictBase | None = None,
        next_value: torch.Tensor | None = None,
        **kwargs,
    ) -> torch.Tensor:
        returns = self.returns(tensordict)
        if not self.loop_penalty:
            return returns
        return loop_penalised_return(returns, self.loop_mask(tensordict, like=returns))

    def forward(
        self,
        tensordict: TensorDictBase,
        *,
        params: TensorDictBase | None = None,
        target_params: TensorDictBase | None = None,
    ) -> TensorDictBase:
        tensordict.set(self.return_key, self.returns(tensordict))
        tensordict.set(self.tensor_keys.value_target, self.value_estimate(tensordict))
        return tensordict

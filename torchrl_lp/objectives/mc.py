"""MC-LP (the paper's Eq. 9): regression of ``Q(s_t, a_t)`` on the loop-penalised Monte-Carlo return.

In TorchRL indexing the reward of step ``k`` is ``("next", "reward")[k]``, so the target of step ``t`` is
``G_t * phi_t`` with ``G_t = sum_{k >= t, same episode} gamma^(k - t) * reward_k`` (the paper's
``sum_{k > t} gamma^(k - t - 1) r_k``). Episodes must be complete: truncated ones count as failures (no bootstrap).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives.value import ValueEstimatorBase
from torchrl.objectives.value.functional import reward2go

from torchrl_lp.objectives._common import LOOP_MASK_KEY, get_loop_mask
from torchrl_lp.objectives.dqn import DQNLPLoss, check_gamma

RETURN_KEY = "return_to_go"
TRAJ_IDS_KEY = ("collector", "traj_ids")
VALID_KEY = ("collector", "mask")

INCOMPLETE_EPISODE_ERR = (
    "Monte-Carlo returns need complete episodes, but {count} episode(s) do not end with ('next', {done!r}) = True "
    "(at the end of the time dimension or where {traj_ids!r} changes). Collect whole episodes "
    "(Collector(..., trajs_per_batch=...)) or store the returns once per finished episode."
)
REWARD_SHAPE_ERR = "Monte-Carlo returns need reward and done of shape [*batch, T, 1] or [N, 1], got {reward} and {done}."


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


class MonteCarloReturnEstimator(ValueEstimatorBase):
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
        return returns * get_loop_mask(tensordict, self.loop_mask_key, like=returns)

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


class MCLPLoss(DQNLPLoss):
    """MC-LP: regression of ``Q(s_t, a_t)`` on ``G_t * phi_t`` over complete episodes (Eq. 9).

    :class:`~torchrl_lp.objectives.DQNLPLoss` (so TorchRL's ``DQNLoss``: action gathering, reductions, priorities,
    padding masks) with :class:`MonteCarloReturnEstimator` as its value estimator and no target network. Inputs are
    whole episodes in the batched ``[B, T]`` layout (several episodes per row allowed, padded rows with
    ``("collector", "mask")``) or flat ``[N]``; or any transitions carrying stored returns (``"return_to_go"``, see
    :meth:`write_returns_to_go`). With
    ``loop_penalty=False`` it equals ``DQNLoss(delay_value=False)`` with TorchRL's TD(1) estimator of the same gamma on
    complete terminated episodes.

    Args:
        value_network: a :class:`~torchrl.modules.QValueActor` (or a module ``DQNLoss`` accepts).

    Keyword Args:
        loop_penalty (bool): multiply the return by the loop mask (``set_keys(loop_mask=...)``). Defaults to True.
        gamma (float): discount in (0, 1]. Defaults to 1.0.
        loss_function (str): ``"l2"``, ``"l1"``, ``"smooth_l1"`` or ``"half_l2"`` (``0.5 * (G - Q)^2``: with
            ``reduction="sum"``, SGD of learning rate alpha is the tabular update ``Q += alpha * (G - Q)``).
            Defaults to ``"l2"``.
        action_space, reduction, use_prioritized_weights: as in ``DQNLoss``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_lp.models import QTable, make_q_value_actor
        >>> loss = MCLPLoss(make_q_value_actor(QTable(num_states=3, num_actions=2), num_actions=2))
        >>> episode = TensorDict({"observation": torch.tensor([0, 1, 0]), "action": torch.tensor([1, 1, 0]),
        ...     "loop_mask": torch.tensor([[True], [False], [True]]),
        ...     "next": {"observation": torch.tensor([1, 0, 2]), "reward": torch.tensor([[0.0], [0.0], [1.0]]),
        ...              "done": torch.tensor([[False], [False], [True]])}}, [3])
        >>> loss.write_returns_to_go(episode)["return_to_go"].squeeze(-1)
        tensor([1., 1., 1.])
        >>> loss(episode)["loss"]  # targets 1, 0, 1 against Q = 0
        tensor(0.6667, grad_fn=<MeanBackward0>)
    """

    @dataclass
    class _AcceptedKeys(DQNLPLoss._AcceptedKeys):
        """DQN-LP's keys (``loop_mask`` included) plus:

        Attributes:
            return_to_go (NestedKey): stored unmasked returns. Defaults to ``"return_to_go"``.
            traj_ids (NestedKey): episode ids. Defaults to ``("collector", "traj_ids")``.
            valid (NestedKey): padding mask of ``traj_format="padded"`` batches. Defaults to ``("collector", "mask")``.
        """

        return_to_go: NestedKey = RETURN_KEY
        traj_ids: NestedKey = TRAJ_IDS_KEY
        valid: NestedKey = VALID_KEY

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(
        self,
        value_network,
        *,
        loop_penalty: bool = True,
        gamma: float = 1.0,
        loss_function: str = "l2",
        action_space=None,
        reduction: str | None = None,
        use_prioritized_weights: str | bool = "auto",
    ) -> None:
        super().__init__(
            value_network,
            loop_penalty=loop_penalty,
            gamma=gamma,
            loss_function=loss_function,
            delay_value=False,
            action_space=action_space,
            reduction=reduction,
            use_prioritized_weights=use_prioritized_weights,
        )

    def make_value_estimator(self, value_type=None, **hyperparams):
        """Builds the :class:`MonteCarloReturnEstimator` (``hyperparams``: ``gamma``, the current one if omitted);
        ``value_type`` must be None."""
        if value_type is not None:
            raise ValueError(f"MCLPLoss uses its Monte-Carlo estimator only, got value_type={value_type}.")
        hyperparams.setdefault("gamma", self.current_gamma())
        return super().make_value_estimator(MonteCarloReturnEstimator(loop_penalty=self.loop_penalty, **hyperparams))

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        super()._forward_value_estimator_keys(**kwargs)
        estimator = self._value_estimator
        if isinstance(estimator, MonteCarloReturnEstimator):
            estimator.loop_mask_key = self.tensor_keys.loop_mask
            estimator.return_key = self.tensor_keys.return_to_go
            estimator.traj_ids_key = self.tensor_keys.traj_ids
            estimator.valid_key = self.tensor_keys.valid

    def _set_in_keys(self):
        keys = {self.tensor_keys.action, ("next", self.tensor_keys.reward), ("next", self.tensor_keys.done)}
        keys.update(self.value_network.in_keys)
        if self.loop_penalty:
            keys.add(self.tensor_keys.loop_mask)
        self._in_keys = sorted(keys, key=str)

    def write_returns_to_go(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes the unmasked returns under ``return_to_go`` (in place) and returns ``tensordict``.

        Call it on whole episodes before ``replay_buffer.extend`` so that sampled transitions carry their return.
        """
        tensordict.set(self.tensor_keys.return_to_go, self.value_estimator.returns(tensordict))
        return tensordict

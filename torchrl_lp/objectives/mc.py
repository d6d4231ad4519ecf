"""MC-LP (the paper's Eq. 9): regression of ``Q(s_t, a_t)`` on the loop-penalised Monte-Carlo return ``G_t * phi_t``.

The returns and their estimator live in :mod:`torchrl_lp.objectives.value`.
"""

from __future__ import annotations

from dataclasses import dataclass

from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from torchrl_lp.objectives.loop_penalty import QValueLPLoss
from torchrl_lp.objectives.value import RETURN_KEY, TRAJ_IDS_KEY, VALID_KEY, MonteCarloReturnEstimator

VALUE_TYPE_ERR = "MCLPLoss uses its Monte-Carlo estimator only, got value_type={value_type}."


class MCLPLoss(QValueLPLoss):
    """MC-LP: regression of ``Q(s_t, a_t)`` on ``G_t * phi_t`` over complete episodes (Eq. 9).

    A sibling of :class:`~torchrl_lp.objectives.DQNLPLoss` under
    :class:`~torchrl_lp.objectives.loop_penalty.QValueLPLoss` (so TorchRL's ``DQNLoss``: action gathering, reductions,
    priorities, padding masks) with :class:`~torchrl_lp.objectives.MonteCarloReturnEstimator` as its value estimator and
    no target network. Inputs are whole episodes in the batched ``[B, T]`` layout (several episodes per row allowed,
    padded rows with ``("collector", "mask")``) or flat ``[N]``; or any transitions carrying stored returns
    (``"return_to_go"``, see :meth:`write_returns_to_go`). With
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
    class _AcceptedKeys(QValueLPLoss._AcceptedKeys):
        """DQN's keys and ``loop_mask`` plus:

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
            raise ValueError(VALUE_TYPE_ERR.format(value_type=value_type))
        hyperparams.setdefault("gamma", self.current_gamma())
        return self._attach_value_estimator(MonteCarloReturnEstimator(loop_penalty=self.loop_penalty, **hyperparams))

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        super()._forward_value_estimator_keys(**kwargs)
        estimator = self._value_estimator
        if isinstance(estimator, MonteCarloReturnEstimator):
            estimator.return_key = self.tensor_keys.return_to_go
            estimator.traj_ids_key = self.tensor_keys.traj_ids
            estimator.valid_key = self.tensor_keys.valid

    def _set_in_keys(self):
        super()._set_in_keys()
        # Returns read neither the next observations nor the terminated flag (truncated episodes are failures).
        unread = {("next", key) for key in self.value_network.in_keys} | {("next", self.tensor_keys.terminated)}
        self._in_keys = sorted(set(self._in_keys) - unread, key=str)

    def write_returns_to_go(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes the unmasked returns under ``return_to_go`` (in place) and returns ``tensordict``.

        Call it on whole episodes before ``replay_buffer.extend`` so that sampled transitions carry their return.
        """
        tensordict.set(self.tensor_keys.return_to_go, self.value_estimator.returns(tensordict))
        return tensordict

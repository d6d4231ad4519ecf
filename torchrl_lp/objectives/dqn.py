"""QL-LP (the paper's Eq. 10 and Algorithm 1): TorchRL's DQN loss with a loop-penalised TD(0) target."""

from __future__ import annotations

from torchrl.objectives import ValueEstimators

from torchrl_lp.objectives.loop_penalty import QValueLPLoss
from torchrl_lp.objectives.value import LoopPenaltyTD0Estimator

LP_ESTIMATOR_ERR = "DQNLPLoss with loop_penalty=True supports the TD0 estimator only, got {value_type}."


class DQNLPLoss(QValueLPLoss):
    """QL-LP: TorchRL's :class:`~torchrl.objectives.DQNLoss` regressing ``Q(s_t, a_t)`` on the loop-penalised target.

    The target is ``r_t`` on terminal transitions and ``(r_t + gamma * max_a Q_target(s_{t+1}, a)) * phi_t`` otherwise
    (truncated transitions bootstrap), from :class:`~torchrl_lp.objectives.LoopPenaltyTD0Estimator`. Double DQN and
    target networks (``delay_value``) work as in the base loss: the bootstrap value is the one the base loss computes.
    With ``loop_penalty=False`` this is exactly ``DQNLoss`` with a TD(0) estimator of the same ``gamma``. A sibling of
    :class:`~torchrl_lp.objectives.MCLPLoss` under :class:`~torchrl_lp.objectives.loop_penalty.QValueLPLoss`.

    Args:
        value_network: a :class:`~torchrl.modules.QValueActor` (or a module ``DQNLoss`` accepts).

    Keyword Args:
        loop_penalty (bool): multiply the target by the loop mask (key ``loop_mask``, see ``set_keys``). Defaults to
            True; the mask must then be in the input.
        gamma (float): discount in (0, 1]. Defaults to 1.0. ``make_value_estimator(gamma=...)`` changes it later;
            ``make_value_estimator()`` without a gamma keeps the current one.
        loss_function (str): ``"l2"``, ``"l1"``, ``"smooth_l1"`` (TorchRL's) or ``"half_l2"``: ``0.5 * (y - Q)^2``,
            with which ``reduction="sum"`` and SGD of learning rate alpha is the tabular Q-learning update
            ``Q(s, a) += alpha * (y - Q(s, a))`` per transition. Defaults to ``"l2"``.
        delay_value, double_dqn, action_space, reduction, use_prioritized_weights: as in ``DQNLoss``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_lp.models import QTable, make_q_value_actor
        >>> actor = make_q_value_actor(QTable(num_states=4, num_actions=2), num_actions=2)
        >>> loss = DQNLPLoss(actor, delay_value=False, loss_function="half_l2", reduction="sum")
        >>> td = TensorDict({"observation": torch.tensor([0, 1]), "action": torch.tensor([1, 0]),
        ...     "loop_mask": torch.tensor([[True], [False]]),
        ...     "next": {"observation": torch.tensor([1, 2]), "reward": torch.tensor([[0.0], [1.0]]),
        ...              "done": torch.tensor([[False], [True]]), "terminated": torch.tensor([[False], [True]])}}, [2])
        >>> loss(td)["loss"]
        tensor(0.5000, grad_fn=<MulBackward0>)
    """

    def __init__(
        self,
        value_network,
        *,
        loop_penalty: bool = True,
        gamma: float = 1.0,
        loss_function: str = "l2",
        delay_value: bool = True,
        double_dqn: bool = False,
        action_space=None,
        reduction: str | None = None,
        use_prioritized_weights: str | bool = "auto",
    ) -> None:
        super().__init__(
            value_network,
            loop_penalty=loop_penalty,
            gamma=gamma,
            loss_function=loss_function,
            delay_value=delay_value,
            double_dqn=double_dqn,
            action_space=action_space,
            reduction=reduction,
            use_prioritized_weights=use_prioritized_weights,
        )

    def make_value_estimator(self, value_type=None, **hyperparams):
        """Builds the loop-penalised TD(0) estimator (``value_type`` None or ``ValueEstimators.TD0``).

        Other TorchRL estimator types are accepted only with ``loop_penalty=False``; an estimator instance or class is
        attached as given (TorchRL's behaviour).
        """
        if value_type in (None, ValueEstimators.TD0):
            hyperparams.setdefault("gamma", self.current_gamma())
            value_type = LoopPenaltyTD0Estimator(
                value_network=self.value_network, loop_penalty=self.loop_penalty, **hyperparams
            )
            hyperparams = {}
        elif self.loop_penalty and isinstance(value_type, ValueEstimators):
            raise ValueError(LP_ESTIMATOR_ERR.format(value_type=value_type))
        return self._attach_value_estimator(value_type, **hyperparams)

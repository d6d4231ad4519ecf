"""QL-LP (the paper's Eq. 10 and Algorithm 1): TorchRL's DQN loss with a loop-penalised TD(0) target."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import dispatch
from tensordict.utils import NestedKey
from torchrl.objectives import DQNLoss, ValueEstimators
from torchrl.objectives.value import TD0Estimator

from torchrl_lp.objectives._common import LOOP_MASK_KEY, get_loop_mask, split_loss_function

GAMMA_ERR = "gamma must lie in (0, 1], got {gamma}."
MISSING_TERMINAL_ERR = (
    "LoopPenaltyTD0Estimator needs {terminated!r} (or, without it, {done!r}) in the input tensordict; both are absent."
)


def check_gamma(gamma: float) -> float:
    """Returns ``gamma`` as a float if it lies in (0, 1], else raises ValueError."""
    if not 0.0 < float(gamma) <= 1.0:
        raise ValueError(GAMMA_ERR.format(gamma=gamma))
    return float(gamma)


class LoopPenaltyTD0Estimator(TD0Estimator):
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
        # TorchRL's estimator set_keys only accepts the keys declared on its own dataclass, hence a plain attribute.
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
        phi = get_loop_mask(tensordict, self.loop_mask_key, like=target)
        return torch.where(terminated, target, target * phi)


class DQNLPLoss(DQNLoss):
    """QL-LP: TorchRL's :class:`~torchrl.objectives.DQNLoss` regressing ``Q(s_t, a_t)`` on the loop-penalised target.

    The target is ``r_t`` on terminal transitions and ``(r_t + gamma * max_a Q_target(s_{t+1}, a)) * phi_t`` otherwise
    (truncated transitions bootstrap). Double DQN and target networks (``delay_value``) work as in the base loss: the
    bootstrap value is the one the base loss computes. With ``loop_penalty=False`` this is exactly ``DQNLoss`` with a
    TD(0) estimator of the same ``gamma``.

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

    @dataclass
    class _AcceptedKeys(DQNLoss._AcceptedKeys):
        """DQN's keys plus ``loop_mask`` (NestedKey): the mask phi, bool or float ``[*batch, 1]``. Defaults to
        ``"loop_mask"``."""

        loop_mask: NestedKey = LOOP_MASK_KEY

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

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
        base_loss_function, self._loss_factor = split_loss_function(loss_function)
        self.loop_penalty = loop_penalty
        super().__init__(
            value_network,
            loss_function=base_loss_function,
            delay_value=delay_value,
            double_dqn=double_dqn,
            action_space=action_space,
            reduction=reduction,
            use_prioritized_weights=use_prioritized_weights,
        )
        self.make_value_estimator(gamma=gamma)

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
            raise ValueError(f"DQNLPLoss with loop_penalty=True supports the TD0 estimator only, got {value_type}.")
        super().make_value_estimator(value_type, **hyperparams)
        # An attached estimator keeps its default keys until they are forwarded (pytorch/rl issue #2503).
        self._forward_value_estimator_keys()
        return self

    def current_gamma(self) -> float:
        """The discount of the attached value estimator (1.0 before one is attached)."""
        estimator = self._value_estimator  # not self.value_estimator: that builds one by calling make_value_estimator
        return 1.0 if estimator is None else float(estimator.gamma)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        super()._forward_value_estimator_keys(**kwargs)
        if isinstance(self._value_estimator, LoopPenaltyTD0Estimator):
            self._value_estimator.loop_mask_key = self.tensor_keys.loop_mask

    def _set_in_keys(self):
        super()._set_in_keys()
        if self.loop_penalty:
            self._in_keys = sorted({*self._in_keys, self.tensor_keys.loop_mask}, key=str)

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Computes the loss (key ``"loss"``) and writes the ``td_error`` priority into ``tensordict``."""
        td_out = super().forward(tensordict)
        if self._loss_factor != 1.0:
            td_out.set("loss", td_out.get("loss") * self._loss_factor)
        return td_out

"""What the three LP losses share: the loop mask phi (its key, fetching and validating it), the mixin that adds it to a
TorchRL loss, and the parent of the two Q-value regressions (QL-LP and MC-LP, siblings under it).

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> td = TensorDict({"loop_mask": torch.tensor([[True], [False]])}, [2])
    >>> get_loop_mask(td, "loop_mask", like=torch.zeros(2, 1))
    tensor([[1.],
            [0.]])
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import dispatch
from tensordict.utils import NestedKey
from torchrl.objectives import DQNLoss

LOOP_MASK_KEY = "loop_mask"

MISSING_MASK_ERR = (
    "loop_penalty=True needs the loop-mask key {key!r} in the input tensordict (bool or float, shape [*batch, 1], "
    "written by torchrl_lp.transforms' loop-mask transform); it is absent. Add the transform, point the loss at the "
    "right key with loss.set_keys(loop_mask=...), or build the loss with loop_penalty=False."
)
MASK_SHAPE_ERR = "The loop mask {key!r} must have shape {expected} ([*batch, 1]), got {shape}."
MASK_DTYPE_ERR = "The loop mask {key!r} must be bool or floating point, got dtype {dtype}."
MASK_VALUE_ERR = "The loop mask {key!r} must hold values in [0, 1], got values from {low} to {high}."

#: The textbook gradient convention, ``0.5 * (y - Q)^2``: with ``reduction="sum"`` one SGD step of learning rate alpha
#: is the tabular update ``Q += alpha * (y - Q)``. TorchRL's ``"l2"`` (mean squared error) has twice that gradient.
HALF_L2 = "half_l2"


def get_loop_mask(tensordict: TensorDictBase, key: NestedKey, *, like: torch.Tensor) -> torch.Tensor:
    """Returns the loop mask phi stored under ``key`` as a tensor of ``like``'s dtype and shape.

    Args:
        tensordict: the input holding the mask (True / 1 where the step keeps its target, False / 0 inside a loop).
        key: the mask's key.
        like: a ``[*batch, 1]`` tensor (a reward or a target) whose shape the mask must have.

    Raises:
        KeyError: the key is absent. ValueError: wrong shape, dtype or values.
    """
    mask = tensordict.get(key, None)
    if mask is None:
        raise KeyError(MISSING_MASK_ERR.format(key=key))
    if mask.shape != like.shape:
        raise ValueError(MASK_SHAPE_ERR.format(key=key, expected=tuple(like.shape), shape=tuple(mask.shape)))
    if mask.dtype != torch.bool:
        if not mask.is_floating_point():
            raise ValueError(MASK_DTYPE_ERR.format(key=key, dtype=mask.dtype))
        if mask.numel() and not bool(((mask >= 0) & (mask <= 1)).all()):
            raise ValueError(MASK_VALUE_ERR.format(key=key, low=mask.min().item(), high=mask.max().item()))
    return mask.to(like.dtype)


def split_loss_function(loss_function: str) -> tuple[str, float]:
    """Maps a loss-function name to TorchRL's name and a factor: ``"half_l2"`` is TorchRL's ``"l2"`` times 0.5."""
    if loss_function == HALF_L2:
        return "l2", 0.5
    return loss_function, 1.0


@dataclass
class LoopMaskKeys:
    """The key every LP loss adds to its TorchRL base's ``_AcceptedKeys`` (``class _AcceptedKeys(LoopMaskKeys,
    Base._AcceptedKeys)``).

    Attributes:
        loop_mask (NestedKey): the mask phi, bool or float ``[*batch, 1]``. Defaults to ``"loop_mask"``.
    """

    loop_mask: NestedKey = LOOP_MASK_KEY


class LoopPenaltyEstimatorMixin:
    """What an LP value estimator adds to TorchRL's: ``loop_penalty`` and the mask's key ``loop_mask_key``.

    The key is a plain attribute (TorchRL's estimator ``set_keys`` only accepts the keys of its own dataclass); the
    losses keep it equal to their ``loop_mask`` key (:meth:`LoopPenaltyLossMixin._forward_value_estimator_keys`).
    """

    loop_penalty: bool
    loop_mask_key: NestedKey

    def loop_mask(self, tensordict: TensorDictBase, *, like: torch.Tensor) -> torch.Tensor:
        """The validated mask phi of ``tensordict``, shaped and typed as ``like``."""
        return get_loop_mask(tensordict, self.loop_mask_key, like=like)


class LoopPenaltyLossMixin:
    """The Loop Penalty's plumbing in a TorchRL loss, written once for the three LP losses (put it before the base).

    It takes the keyword ``loop_penalty`` (stored before the base's ``__init__`` runs), reads the mask under the
    ``loop_mask`` key (:class:`LoopMaskKeys`), adds that key to ``in_keys`` when the penalty is on, and forwards it to
    an LP value estimator (:class:`LoopPenaltyEstimatorMixin`).
    """

    tensor_keys: LoopMaskKeys

    def __init__(self, *args, loop_penalty: bool = True, **kwargs) -> None:
        self.loop_penalty = loop_penalty  # before the base's __init__, whose hooks may read it
        super().__init__(*args, **kwargs)

    def loop_mask(self, tensordict: TensorDictBase, *, like: torch.Tensor) -> torch.Tensor:
        """The validated mask phi under the ``loop_mask`` key, shaped and typed as ``like``."""
        return get_loop_mask(tensordict, self.tensor_keys.loop_mask, like=like)

    def loop_penalised(self, value: torch.Tensor, tensordict: TensorDictBase) -> torch.Tensor:
        """``value * phi`` with the Loop Penalty; ``value`` itself, unread mask, without it."""
        if not self.loop_penalty:
            return value
        return value * self.loop_mask(tensordict, like=value)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        super()._forward_value_estimator_keys(**kwargs)
        if isinstance(self._value_estimator, LoopPenaltyEstimatorMixin):
            self._value_estimator.loop_mask_key = self.tensor_keys.loop_mask

    def _set_in_keys(self):
        super()._set_in_keys()
        if self.loop_penalty:
            self._in_keys = sorted({*self._in_keys, self.tensor_keys.loop_mask}, key=str)


class QValueLPLoss(LoopPenaltyLossMixin, DQNLoss):
    """The parent of QL-LP and MC-LP: TorchRL's Q-value regression (:class:`~torchrl.objectives.DQNLoss`: action
    gathering, reductions, priorities, padding masks) of ``Q(s_t, a_t)`` on its value estimator's loop-penalised target.

    The subclasses choose the estimator (:meth:`make_value_estimator`); this class adds the ``"half_l2"`` loss function
    and keeps ``gamma`` across ``make_value_estimator()`` calls.

    Args:
        value_network: a :class:`~torchrl.modules.QValueActor` (or a module ``DQNLoss`` accepts).

    Keyword Args:
        loop_penalty (bool): penalise the target with the loop mask. Defaults to True.
        gamma (float): discount in (0, 1]. Defaults to 1.0.
        loss_function (str): TorchRL's names or ``"half_l2"`` (:data:`HALF_L2`). Defaults to ``"l2"``.
        **kwargs: passed on to ``DQNLoss``.
    """

    @dataclass
    class _AcceptedKeys(LoopMaskKeys, DQNLoss._AcceptedKeys):
        """DQN's keys plus ``loop_mask`` (:class:`LoopMaskKeys`)."""

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(
        self, value_network, *, loop_penalty: bool = True, gamma: float = 1.0, loss_function: str = "l2", **kwargs
    ):
        base_loss_function, self._loss_factor = split_loss_function(loss_function)
        super().__init__(value_network, loop_penalty=loop_penalty, loss_function=base_loss_function, **kwargs)
        self.make_value_estimator(gamma=gamma)

    def current_gamma(self) -> float:
        """The discount of the attached value estimator (1.0 before one is attached)."""
        estimator = self._value_estimator  # not self.value_estimator: that builds one by calling make_value_estimator
        return 1.0 if estimator is None else float(estimator.gamma)

    def _attach_value_estimator(self, value_type=None, **hyperparams):
        """TorchRL's ``make_value_estimator``, then the keys forwarded to the estimator."""
        super().make_value_estimator(value_type, **hyperparams)
        # An attached estimator keeps its default keys until they are forwarded (pytorch/rl issue #2503).
        self._forward_value_estimator_keys()
        return self

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Computes the loss (key ``"loss"``) and writes the ``td_error`` priority into ``tensordict``."""
        td_out = super().forward(tensordict)
        if self._loss_factor != 1.0:
            td_out.set("loss", td_out.get("loss") * self._loss_factor)
        return td_out

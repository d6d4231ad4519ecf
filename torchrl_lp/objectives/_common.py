"""Shared pieces of the LP losses: fetching and validating the loop mask, and the half-squared-error option."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

LOOP_MASK_KEY = "loop_mask"

MISSING_MASK_ERR = (
    "loop_penalty=True needs the loop-mask key {key!r} in the input tensordict (bool or float, shape [*batch, 1], "
    "written by torchrl_lp.transforms' loop-mask transform); it is absent. Add the transform, point the loss at the "
    "right key with loss.set_keys(loop_mask=...), or build the loss with loop_penalty=False."
)
MASK_SHAPE_ERR = "The loop mask {key!r} must have shape {expected} ([*batch, 1]), got {shape}."
MASK_DTYPE_ERR = "The loop mask {key!r} must be bool or floating point, got dtype {dtype}."
MASK_VALUE_ERR = "The loop mask {key!r} must hold values in [0, 1], got values from {low} to {high}."

#: The textbook gradient convention, ``0.5 * (y - Q)^2``: with ``reduction="sum"`` one SGD step of learning rate alpha is
#: the tabular update ``Q += alpha * (y - Q)``. TorchRL's ``"l2"`` (mean squared error) has twice that gradient.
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

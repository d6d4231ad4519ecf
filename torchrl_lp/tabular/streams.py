"""Counter-based random numbers: a uniform in [0, 1) as a pure function of integer counters, vectorised in torch.

A seed's randomness must not depend on which other seeds share its batch, nor on how many steps the batch happened to
run. A stateful generator cannot promise that (its draws depend on the shape of every earlier call); a hash of the
counters ``(seed, episode, step, stream)`` can. The hash is SplitMix64's finaliser (Steele, Lea & Flood 2014), chained
once per counter, in wrapping int64 arithmetic.
"""

from __future__ import annotations

import torch

__all__ = ["mix64", "uniforms"]

NO_COUNTER_ERR = "uniforms needs at least one counter."

_MASK64 = (1 << 64) - 1


def _signed(constant: int) -> int:
    """A 64-bit constant as the int64 with the same bits."""
    return constant - (1 << 64) if constant >= 1 << 63 else constant


_GOLDEN = _signed(0x9E3779B97F4A7C15)
_M1 = _signed(0xBF58476D1CE4E5B9)
_M2 = _signed(0x94D049BB133111EB)
_UNIT = 2.0**-53


def _shift_right(x: torch.Tensor, bits: int) -> torch.Tensor:
    """Logical right shift of int64 bit patterns (torch's ``>>`` is arithmetic: it copies the sign bit)."""
    return (x >> bits) & ((1 << (64 - bits)) - 1)


def mix64(x: torch.Tensor) -> torch.Tensor:
    """SplitMix64's output function of ``x + golden ratio`` on int64 tensors (bit patterns of unsigned 64-bit words).

    Examples:
        >>> import torch
        >>> mix64(torch.tensor([0])).tolist()  # SplitMix64's first output from state 0: 0xE220A8397B1DCDAF
        [-2152535657050944081]
    """
    x = x + _GOLDEN
    x = (x ^ _shift_right(x, 30)) * _M1
    x = (x ^ _shift_right(x, 27)) * _M2
    return x ^ _shift_right(x, 31)


def uniforms(*counters: torch.Tensor | int) -> torch.Tensor:
    """Float64 uniforms in [0, 1), one per element of the broadcast of ``counters``, each a hash of its counters alone.

    Args:
        *counters: int64 tensors (or ints) that broadcast together, e.g. seeds ``[N, 1, 1]``, episodes ``[1, E, 1]``,
            steps ``[1, 1, T]``. Non-negative values below 2^62 keep distinct tuples apart.

    Examples:
        >>> import torch
        >>> u = uniforms(torch.tensor([[0], [1]]), torch.arange(3))
        >>> u.shape, bool(((u >= 0) & (u < 1)).all())
        (torch.Size([2, 3]), True)
        >>> bool((uniforms(1, torch.arange(3)) == u[1]).all())  # the same counters, the same numbers
        True
    """
    if not counters:
        raise ValueError(NO_COUNTER_ERR)
    state = torch.zeros((), dtype=torch.int64)
    for counter in counters:
        state = mix64(state ^ torch.as_tensor(counter, dtype=torch.int64))
    return _shift_right(state, 11).to(torch.float64) * _UNIT

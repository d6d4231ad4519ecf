"""The functional core of the Loop Penalty: loop masks from state keys or from a pairwise similarity predicate.

Definition (the paper's Theorem 3, strict form). For an episode with states ``s_0 .. s_{T-1}``,

    phi_t = 0  if there are i < t < j in the same episode with s_i "equal" to s_j,
    phi_t = 1  otherwise.

``phi_t = 1`` means step ``t`` keeps its value target; ``phi_t = 0`` means it lies strictly inside a loop. For an exact
(hashable) notion of equality, step t lies inside a loop iff it lies strictly between the first and the last occurrence
of some state of its episode, which :func:`loop_mask` decides with one stable sort and a running maximum. For a general
similarity predicate (not transitive, e.g. an epsilon ball), :func:`loop_mask_pairwise` finds for every step i the last
step j > i of its episode similar to it, and a running maximum decides every t; similarity blocks are computed in
chunks.

Both functions take rows ``[*B, T]`` (time last) whose episodes are delimited by ``done`` (True on the last step of each
episode); rows are independent and may hold several episodes back to back. The last episode of a row is treated as
ending at the row's end, whatever ``done`` says there: callers that cannot guarantee complete episodes use
:class:`~torchrl_lp.transforms.LoopMaskTransform`, which holds unfinished episodes back.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

__all__ = ["episode_ids", "loop_mask", "loop_mask_pairwise"]

SHAPE_MISMATCH_ERR = "{name} must have the shape of done {done_shape}, got {shape}."
KEY_DTYPE_ERR = "state_keys must be an integer tensor (int64 keys from a keyed metric), got dtype {dtype}."
DONE_DTYPE_ERR = "done must be a bool tensor, got dtype {dtype}."
NO_TIME_DIM_ERR = "{name} needs at least one (time) dimension, got a 0-d tensor."
CHUNK_ERR = "chunk_size must be a positive integer, got {chunk_size}."
PREDICATE_SHAPE_ERR = "similar(a, b) must return a bool tensor of shape {expected}, got {shape} with dtype {dtype}."


def _check_done(done: torch.Tensor) -> None:
    if done.dtype != torch.bool:
        raise TypeError(DONE_DTYPE_ERR.format(dtype=done.dtype))
    if done.ndim == 0:
        raise ValueError(NO_TIME_DIM_ERR.format(name="done"))


def episode_ids(done: torch.Tensor) -> torch.Tensor:
    """Numbers the episodes of rows ``[*B, T]`` consecutively, in row-major order.

    A new episode starts at the first step of every row and after every step where ``done`` is True.

    Args:
        done (torch.Tensor): bool tensor ``[*B, T]``, True on the last step of each episode.

    Returns:
        int64 tensor of the shape of ``done``.

    Examples:
        >>> import torch
        >>> episode_ids(torch.tensor([[False, True, False], [False, False, True]]))
        tensor([[0, 0, 1],
                [2, 2, 2]])
    """
    _check_done(done)
    flat = done.reshape(-1)
    if flat.numel() == 0:
        return torch.zeros(done.shape, dtype=torch.int64, device=done.device)
    starts = torch.empty_like(flat)
    starts[1:] = flat[:-1]
    starts[:: done.shape[-1]] = True
    return (starts.cumsum(0) - 1).reshape(done.shape)


def _compact(keys: torch.Tensor) -> torch.Tensor:
    """The same order and ties in int32 when the key range allows: a 32-bit sort is markedly faster."""
    low, high = torch.aminmax(keys)
    if int(high) - int(low) < 2**31:
        return (keys - low).to(torch.int32)
    return keys


def loop_mask(state_keys: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
    """Exact loop mask from integer state keys, without any Python loop over steps or episodes.

    Args:
        state_keys (torch.Tensor): integer tensor ``[*B, T]``; two steps are the same state iff their keys are equal.
        done (torch.Tensor): bool tensor ``[*B, T]``, True on the last step of each episode.

    Returns:
        bool tensor ``[*B, T]``: True where step t keeps its target, False where it lies strictly inside a loop.

    Examples:
        >>> import torch
        >>> keys = torch.tensor([3, 5, 3, 7, 5, 9])
        >>> done = torch.tensor([False, False, False, False, False, True])
        >>> loop_mask(keys, done)  # loops 3..3 (step 1) and 5..5 (steps 2, 3)
        tensor([ True, False, False, False,  True,  True])
        >>> loop_mask(keys, torch.tensor([False, False, True, False, False, True]))  # two episodes
        tensor([ True, False,  True,  True,  True,  True])
    """
    _check_done(done)
    if state_keys.shape != done.shape:
        raise ValueError(
            SHAPE_MISMATCH_ERR.format(name="state_keys", done_shape=tuple(done.shape), shape=tuple(state_keys.shape))
        )
    if state_keys.dtype.is_floating_point or state_keys.dtype.is_complex or state_keys.dtype == torch.bool:
        raise TypeError(KEY_DTYPE_ERR.format(dtype=state_keys.dtype))
    n = done.numel()
    if n == 0:
        return torch.ones_like(done)
    episodes = episode_ids(done).reshape(-1)
    if n < 2**31:
        episodes = episodes.to(torch.int32)  # halves the memory traffic of the gather below
    # Stable: equal keys stay in time order, so sorted neighbours with the same key and episode are consecutive
    # occurrences of one state: each step learns the next time its state recurs in its episode.
    sorted_keys, order = torch.sort(_compact(state_keys.reshape(-1)), stable=True)
    sorted_episodes = episodes.index_select(0, order)
    recurs = (sorted_keys[1:] == sorted_keys[:-1]) & (sorted_episodes[1:] == sorted_episodes[:-1])
    next_occurrence = torch.full_like(order, -1)
    next_occurrence.scatter_(0, order[:-1], torch.where(recurs, order[1:], -1))
    # reach[t] = the latest recurrence of any state seen before t. t lies inside a loop iff reach[t] > t, or t itself
    # recurs (reach[t] == t) and recurs again later. Earlier episodes' recurrences end before t's episode starts, so one
    # running maximum over the flat order respects episode and row boundaries.
    reach = torch.empty_like(next_occurrence)
    reach[0] = -1
    reach[1:] = next_occurrence[:-1]
    reach = reach.cummax(0).values
    step = torch.arange(n, device=done.device)
    keep = (reach < step) | ((reach == step) & (next_occurrence < 0))
    return keep.reshape(done.shape)


def loop_mask_pairwise(
    states: torch.Tensor,
    done: torch.Tensor,
    similar: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    *,
    chunk_size: int = 256,
) -> torch.Tensor:
    """Loop mask from a pairwise similarity predicate (for metrics that cannot be hashed into keys).

    Args:
        states (torch.Tensor): ``[*B, T, *F]``, the states (or embeddings) of each step.
        done (torch.Tensor): bool tensor ``[*B, T]``, True on the last step of each episode.
        similar (callable): ``similar(a, b)`` with ``a`` of shape ``[R, n, *F]`` and ``b`` of shape ``[R, m, *F]``
            returns a bool tensor ``[R, n, m]``: whether ``a[r, i]`` and ``b[r, j]`` are the same state.

    Keyword Args:
        chunk_size (int): the number of steps ``i`` compared with a whole row at once. Memory is
            ``O(R * chunk_size * T)`` instead of ``O(R * T^2)``.

    Returns:
        bool tensor ``[*B, T]``: True where step t keeps its target.

    Examples:
        >>> import torch
        >>> positions = torch.tensor([[0.0], [1.0], [0.05], [2.0]])
        >>> done = torch.tensor([False, False, False, True])
        >>> loop_mask_pairwise(positions, done, lambda a, b: torch.cdist(a, b) <= 0.1)
        tensor([ True, False,  True,  True])
    """
    _check_done(done)
    if states.shape[: done.ndim] != done.shape:
        raise ValueError(
            SHAPE_MISMATCH_ERR.format(
                name="states' leading dims", done_shape=tuple(done.shape), shape=tuple(states.shape)
            )
        )
    if not isinstance(chunk_size, int) or chunk_size < 1:
        raise ValueError(CHUNK_ERR.format(chunk_size=chunk_size))
    if done.numel() == 0:
        return torch.ones_like(done)
    length = done.shape[-1]
    rows = states.reshape(-1, length, *states.shape[done.ndim :])
    row_episodes = episode_ids(done).reshape(-1, length)
    several_episodes = bool((row_episodes[:, 0] != row_episodes[:, -1]).any())
    # Later steps in reverse time order: the first similar column is the LAST similar step, found by one max().
    reversed_rows = rows.flip(1)
    reversed_episodes = row_episodes.flip(1)
    steps = torch.arange(length, device=done.device)
    last_similar = torch.full(row_episodes.shape, -1, dtype=torch.int64, device=done.device)
    for start in range(0, length - 1, chunk_size):
        stop = min(start + chunk_size, length)
        candidates = length - 1 - start  # steps j = length - 1 .. start + 1
        block = similar(rows[:, start:stop], reversed_rows[:, :candidates])
        expected = (rows.shape[0], stop - start, candidates)
        if block.shape != expected or block.dtype != torch.bool:
            raise ValueError(PREDICATE_SHAPE_ERR.format(expected=expected, shape=tuple(block.shape), dtype=block.dtype))
        block = block & (steps[start:stop, None] < steps.flip(0)[None, :candidates])  # only j > i
        if several_episodes:
            block = block & (row_episodes[:, start:stop, None] == reversed_episodes[:, None, :candidates])
        found, column = block.view(torch.uint8).max(dim=-1)  # the index of the first maximal value, as argmax
        last_similar[:, start:stop] = torch.where(found.bool(), length - 1 - column, -1)
    # t is inside a loop iff some earlier i of its episode has a similar state after t. Earlier episodes' j never
    # exceed their own episode's end, so a running max over the whole row stays within each episode.
    shifted = torch.full_like(last_similar, -1)
    shifted[:, 1:] = last_similar[:, :-1]
    reach = shifted.cummax(dim=-1).values
    return (reach <= steps).reshape(done.shape)

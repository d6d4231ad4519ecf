"""State-similarity metrics: when are two states "the same" for the loop mask? The user's extension point.

Two kinds:

- :class:`KeyedMetric` maps every state to an int64 key; equal keys mean equal states. The mask then costs one sort
  (:func:`~torchrl_lp.transforms.functional.loop_mask`). Keys only need to be consistent within one call of
  :meth:`KeyedMetric.keys`: the transform always computes the keys of whole episodes in one call.
- :class:`PairwiseMetric` decides similarity of two states directly (an epsilon ball, a learned embedding); the mask
  then compares all pairs of steps of an episode, in chunks
  (:func:`~torchrl_lp.transforms.functional.loop_mask_pairwise`).

Built in: :class:`ExactMatch`, :class:`GridCell` (the paper's privileged position variant), :class:`GridCellRevisits`
(a cell counts as revisited only after the agent left it: turning in place is no loop), :class:`GreedyLoops` (only
loops made of greedy actions), :class:`EpsilonBall`, and :class:`KeyFunction` / :class:`EmbeddingBall` to build a metric
from any callable or ``nn.Module``. All are constructible
from hydra configs (``_target_: torchrl_lp.transforms.GridCell``).
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torch import nn

from .functional import episode_ids

__all__ = [
    "SimilarityMetric",
    "KeyedMetric",
    "PairwiseMetric",
    "ExactMatch",
    "GridCell",
    "GridCellRevisits",
    "GreedyLoops",
    "revisit_keys",
    "EpsilonBall",
    "KeyFunction",
    "EmbeddingBall",
]


def as_nested_key(key) -> NestedKey:
    """A NestedKey from a string, a tuple, or a list (as hydra configs give nested keys)."""
    if isinstance(key, str):
        return key
    return unravel_key(tuple(key))


def _unique_row_keys(rows: torch.Tensor) -> torch.Tensor:
    """Collision-free int64 keys for the rows of a 2-d tensor: equal rows get equal keys, unequal rows never collide."""
    if rows.shape[0] == 0:
        return torch.zeros(0, dtype=torch.int64, device=rows.device)
    return torch.unique(rows, dim=0, return_inverse=True)[1]


class SimilarityMetric(abc.ABC):  # noqa: B024 (no abstract method on purpose: KeyedMetric/PairwiseMetric declare them)
    """Base of all metrics: reads ``in_keys`` from a TensorDict of steps.

    Args:
        in_keys (sequence of NestedKey): the entries of each step the metric reads.
    """

    MISSING_KEY_ERR = "{metric} reads the key {key!r}, which the tensordict does not hold (it has {keys})."

    def __init__(self, in_keys: Sequence[NestedKey]):
        self.in_keys = [as_nested_key(key) for key in in_keys]

    def _read(self, tensordict: TensorDictBase) -> list[torch.Tensor]:
        values = []
        for key in self.in_keys:
            value = tensordict.get(key, None)
            if value is None:
                raise KeyError(
                    self.MISSING_KEY_ERR.format(
                        metric=type(self).__name__, key=key, keys=sorted(map(str, tensordict.keys(True, True)))
                    )
                )
            values.append(value)  # a TensorDict's entries always lead with its batch dims
        return values

    def __repr__(self) -> str:
        return f"{type(self).__name__}(in_keys={self.in_keys})"


class KeyedMetric(SimilarityMetric):
    """A metric that maps each state to an int64 key (the fast path). Subclasses implement :meth:`keys`."""

    @abc.abstractmethod
    def keys(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Returns int64 keys of shape ``tensordict.shape``."""


class PairwiseMetric(SimilarityMetric):
    """A metric that decides similarity of two states (the general path).

    Subclasses implement :meth:`states` (a tensor ``[*batch, *F]`` per step) and :meth:`similar`.
    """

    @abc.abstractmethod
    def states(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Returns the per-step tensor ``[*tensordict.shape, *F]`` that :meth:`similar` compares."""

    @abc.abstractmethod
    def similar(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """``a`` ``[R, n, *F]``, ``b`` ``[R, m, *F]`` -> bool ``[R, n, m]``."""


class ExactMatch(KeyedMetric):
    """Exact equality of a whole observation tensor of any dtype and shape.

    Equal tensors get equal keys and unequal tensors never collide: keys are the rank of each distinct value, not a
    hash. Floating-point ``-0.0`` equals ``0.0``; NaN (never equal to itself) is rejected.

    Args:
        key (NestedKey): the observation entry, e.g. ``"observation"`` or ``"position"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"position": torch.tensor([[0, 1], [2, 3], [0, 1]])}, batch_size=[3])
        >>> ExactMatch("position").keys(td)
        tensor([0, 1, 0])
    """

    NAN_ERR = "ExactMatch: entry {key!r} holds NaN, which is never equal to itself; clean the observation first."

    def __init__(self, key: NestedKey):
        super().__init__([key])

    def keys(self, tensordict: TensorDictBase) -> torch.Tensor:
        (value,) = self._read(tensordict)
        rows = value.reshape(tensordict.batch_size.numel(), -1)
        if rows.dtype.is_floating_point:
            if torch.isnan(rows).any():
                raise ValueError(self.NAN_ERR.format(key=self.in_keys[0]))
            rows = rows + 0.0  # -0.0 + 0.0 == +0.0: equal floats get equal bytes
        if rows.shape[1] == 1 and not rows.dtype.is_floating_point and rows.dtype != torch.uint64:
            keys = rows[:, 0].to(torch.int64)  # an integer scalar (e.g. a cell index) is its own key
        else:
            byte_rows = rows.contiguous().view(torch.uint8).reshape(rows.shape[0], -1)
            keys = _unique_row_keys(byte_rows)
        return keys.reshape(tensordict.shape)


class GridCell(KeyedMetric):
    """Discretised continuous position: two states are the same iff they fall in the same grid cell.

    The paper's privileged-information variant (ViZDoom x/y, an end-effector pose): the env exposes the position for
    training only, the policy never reads it.

    Args:
        key (NestedKey): the position entry, shape ``[*batch, D]``.
        cell_size (float or sequence of float): the cell edge, one for all dimensions or one per dimension.

    Keyword Args:
        origin (float or sequence of float): the corner of cell 0 (default 0).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"position": torch.tensor([[0.1, 0.2], [0.9, 0.4], [1.2, 0.3]])}, batch_size=[3])
        >>> GridCell("position", cell_size=1.0).keys(td)
        tensor([0, 0, 1])
    """

    CELL_SIZE_ERR = "GridCell: cell_size must be finite and > 0, got {cell_size}."
    NONFINITE_ERR = (
        "GridCell: entry {key!r} holds NaN or inf positions (first at flat index {index}); cells are undefined."
    )

    def __init__(self, key: NestedKey, cell_size: float | Sequence[float], *, origin: float | Sequence[float] = 0.0):
        super().__init__([key])
        sizes = torch.as_tensor(cell_size, dtype=torch.float64)
        if sizes.numel() == 0 or not torch.isfinite(sizes).all() or (sizes <= 0).any():
            raise ValueError(self.CELL_SIZE_ERR.format(cell_size=cell_size))
        self.cell_size = sizes
        self.origin = torch.as_tensor(origin, dtype=torch.float64)

    def cells(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The integer cell coordinates ``[*batch, D]``."""
        value = self._read(tensordict)[0]
        position = value.to(torch.float64)
        if position.ndim == tensordict.ndim:
            position = position.unsqueeze(-1)
        finite = torch.isfinite(position)
        if not finite.all():
            index = int((~finite).reshape(-1).nonzero()[0])
            raise ValueError(self.NONFINITE_ERR.format(key=self.in_keys[0], index=index))
        return torch.floor((position - self.origin.to(position.device)) / self.cell_size.to(position.device)).to(
            torch.int64
        )

    def keys(self, tensordict: TensorDictBase) -> torch.Tensor:
        cells = self.cells(tensordict)
        cells = cells.reshape(
            tensordict.batch_size.numel(), cells.shape[-1]
        )  # explicit D: -1 is ambiguous on an empty batch
        return _unique_row_keys(cells).reshape(tensordict.shape)


def revisit_keys(keys: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
    """Keys under which a state recurs only when its episode left it and came back.

    A state that occupies a single run of consecutive steps of its episode (the agent stayed, e.g. turned in place,
    then left for good) gets a distinct key at every step, so the loop mask finds no loop in the run; a state entered
    again after leaving keeps one key for all its steps, so everything between its first and last visit is a loop.

    Args:
        keys (torch.Tensor): int64 ``[*B, T]`` state keys (a :class:`KeyedMetric`'s).
        done (torch.Tensor): bool ``[*B, T]``, True on the last step of each episode.

    Examples:
        >>> import torch
        >>> from torchrl_lp.transforms.functional import loop_mask
        >>> keys, done = torch.tensor([4, 4, 4, 5, 6]), torch.tensor([False, False, False, False, True])
        >>> loop_mask(keys, done), loop_mask(revisit_keys(keys, done), done)  # turning in place in cell 4
        (tensor([ True, False,  True,  True,  True]), tensor([True, True, True, True, True]))
        >>> loop_mask(revisit_keys(torch.tensor([4, 4, 5, 4, 6]), done), done)  # left cell 4 and came back
        tensor([ True, False, False,  True,  True])
    """
    flat_keys, episodes = keys.reshape(-1), episode_ids(done).reshape(-1)
    if flat_keys.numel() == 0:
        return keys.clone()
    run_starts = torch.ones_like(flat_keys, dtype=torch.bool)
    run_starts[1:] = (flat_keys[1:] != flat_keys[:-1]) | (episodes[1:] != episodes[:-1])
    groups = _unique_row_keys(torch.stack([episodes, flat_keys], dim=1))  # one group per (episode, state)
    runs_of_group = torch.bincount(groups[run_starts], minlength=int(groups.max()) + 1)
    steps = torch.arange(flat_keys.numel(), device=keys.device)
    return torch.where(runs_of_group[groups] > 1, groups, -1 - steps).reshape(keys.shape)


class GridCellRevisits(GridCell):
    """:class:`GridCell`, but a cell is the same state again only after the agent left it and came back.

    With plain :class:`GridCell`, the steps of an agent that turns in place share a cell, so every step of the turn
    but the first and last is "inside a loop" and masked; on ViZDoom a detour's turns alone mask about a fifth of its
    steps (``recipes/conf/env/doom.yaml``). Here a cell that the episode occupies in one run of steps is never a loop;
    a cell entered again after leaving it is (with all the steps between, the turns there included). Reads the
    episodes' ``done`` to tell runs and episodes apart, so call it on whole episodes (as the loop mask does).

    Args:
        key, cell_size, origin: as :class:`GridCell`.

    Keyword Args:
        done_key (NestedKey): the episode-end flag. Default ``("next", "done")``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"position": torch.tensor([[0.1], [0.2], [1.5], [2.5]]),
        ...                  ("next", "done"): torch.tensor([[False], [False], [False], [True]])}, batch_size=[4])
        >>> metric = GridCellRevisits("position", cell_size=1.0)
        >>> bool((metric.keys(td)[0] != metric.keys(td)[1]))  # two steps in cell 0, never left: no loop
        True
    """

    def __init__(
        self,
        key: NestedKey,
        cell_size: float | Sequence[float],
        *,
        origin: float | Sequence[float] = 0.0,
        done_key: NestedKey = ("next", "done"),
    ):
        super().__init__(key, cell_size, origin=origin)
        self.in_keys.append(as_nested_key(done_key))

    def keys(self, tensordict: TensorDictBase) -> torch.Tensor:
        done = self._read(tensordict)[1].reshape(tensordict.shape)
        return revisit_keys(super().keys(tensordict), done)


class GreedyLoops(KeyedMetric):
    """Another keyed metric restricted to loops made entirely of greedy actions (an LP variant).

    Steps ``i < j`` of an episode are the same state only if ``metric`` says so and no action taken in ``i .. j - 1``
    was exploratory (``explored_key``, written by :class:`~torchrl_lp.training.EpisodeEpsilonGreedy`). LP with every
    loop masked charges a route for each exploratory detour taken on it, so a long route (more steps, more detours)
    looks worse than it is; masking only the loops the greedy policy itself makes keeps the penalty on cycling and off
    exploration.

    Args:
        metric (KeyedMetric): the underlying notion of "the same state".

    Keyword Args:
        explored_key (NestedKey): bool ``[*batch]`` or ``[*batch, 1]``, True where the action was a random one.
            Default ``"explored"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_lp.transforms.functional import loop_mask
        >>> td = TensorDict({"observation": torch.tensor([0, 1, 0, 2, 0]),
        ...                  "explored": torch.tensor([False, False, True, False, False])}, batch_size=[5])
        >>> done = torch.tensor([False, False, False, False, True])
        >>> loop_mask(GreedyLoops(ExactMatch("observation")).keys(td), done)  # 0 -> 1 -> 0 greedy; 0 -> 2 -> 0 explored
        tensor([ True, False,  True,  True,  True])
    """

    TYPE_ERR = "GreedyLoops wraps a KeyedMetric, got {metric}."

    def __init__(self, metric: KeyedMetric, *, explored_key: NestedKey = "explored"):
        if not isinstance(metric, KeyedMetric):
            raise TypeError(self.TYPE_ERR.format(metric=type(metric).__name__))
        super().__init__([*metric.in_keys, explored_key])
        self.metric = metric

    def keys(self, tensordict: TensorDictBase) -> torch.Tensor:
        explored = self._read(tensordict)[-1].reshape(-1).to(torch.int64)
        segment = explored.cumsum(0) - explored  # exploratory actions before each step: equal within a greedy stretch
        base = self.metric.keys(tensordict).reshape(-1)
        return _unique_row_keys(torch.stack([base, segment], dim=1)).reshape(tensordict.shape)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(metric={self.metric!r}, explored_key={self.in_keys[-1]!r})"


class _BallMetric(PairwiseMetric):
    """States within distance ``eps`` (p-norm) of each other are the same; subclasses say what is compared."""

    EPS_ERR = "{metric}: eps must be finite and > 0, got {eps}."

    def __init__(self, in_keys: Sequence[NestedKey], eps: float, p: float):
        super().__init__(in_keys)
        if not math.isfinite(eps) or eps <= 0:
            raise ValueError(self.EPS_ERR.format(metric=type(self).__name__, eps=eps))
        self.eps = float(eps)
        self.p = float(p)

    def similar(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return torch.cdist(a, b, p=self.p) <= self.eps


class EpsilonBall(_BallMetric):
    """Two states are the same iff their distance is at most ``eps`` (not transitive: uses the pairwise path).

    Args:
        key (NestedKey): the entry compared, shape ``[*batch, *F]`` (flattened to vectors).
        eps (float): the radius, > 0.

    Keyword Args:
        p (float): the norm of the distance (default 2).

    Examples:
        >>> import torch
        >>> metric = EpsilonBall("position", eps=0.5)
        >>> metric.similar(torch.tensor([[[0.0, 0.0]]]), torch.tensor([[[0.3, 0.3], [1.0, 0.0]]]))
        tensor([[[ True, False]]])
    """

    NONFINITE_ERR = "EpsilonBall: entry {key!r} holds NaN or inf values; distances are undefined."

    def __init__(self, key: NestedKey, eps: float, *, p: float = 2.0):
        super().__init__([key], eps, p)

    def states(self, tensordict: TensorDictBase) -> torch.Tensor:
        (value,) = self._read(tensordict)
        if not torch.isfinite(value).all():
            raise ValueError(self.NONFINITE_ERR.format(key=self.in_keys[0]))
        return value.reshape(*tensordict.shape, -1).to(torch.float32)


class KeyFunction(KeyedMetric):
    """A keyed metric from any callable: ``fn(*values) -> int64 keys`` of shape ``[*batch]``.

    Args:
        fn (callable): receives the ``in_keys`` entries (in order) and returns integer keys.

    Keyword Args:
        in_keys (sequence of NestedKey): the entries passed to ``fn``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"observation": torch.tensor([4, 9, 14])}, batch_size=[3])
        >>> KeyFunction(lambda obs: obs % 5, in_keys=["observation"]).keys(td)  # the column of a 5-wide grid
        tensor([4, 4, 4])
    """

    KEYS_ERR = "KeyFunction: fn must return integer keys of shape {expected}, got {shape} with dtype {dtype}."

    def __init__(self, fn: Callable[..., torch.Tensor], *, in_keys: Sequence[NestedKey]):
        super().__init__(in_keys)
        self.fn = fn

    def keys(self, tensordict: TensorDictBase) -> torch.Tensor:
        keys = self.fn(*self._read(tensordict))
        if keys.shape != tensordict.shape or keys.dtype.is_floating_point or keys.dtype == torch.bool:
            raise ValueError(
                self.KEYS_ERR.format(expected=tuple(tensordict.shape), shape=tuple(keys.shape), dtype=keys.dtype)
            )
        return keys.to(torch.int64)


class EmbeddingBall(_BallMetric):
    """Similarity in a (learned) embedding space: ``||embed(s_i) - embed(s_j)||_p <= eps``.

    The embedding runs without gradients: the mask is a training signal, not part of the model being trained.

    Args:
        embedding (callable or nn.Module): maps the ``in_keys`` entries ``[N, ...]`` to embeddings ``[N, D]``.

    Keyword Args:
        in_keys (sequence of NestedKey): the entries passed to ``embedding``.
        eps (float): the radius in embedding space, > 0.
        p (float): the norm (default 2).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> metric = EmbeddingBall(torch.nn.Flatten(), in_keys=["pixels"], eps=1.0)
        >>> td = TensorDict({"pixels": torch.zeros(3, 1, 4, 4)}, batch_size=[3])
        >>> metric.states(td).shape
        torch.Size([3, 16])
    """

    EMBEDDING_ERR = "EmbeddingBall: the embedding must return a tensor of shape [{n}, D], got {shape}."

    def __init__(
        self,
        embedding: Callable[..., torch.Tensor] | nn.Module,
        *,
        in_keys: Sequence[NestedKey],
        eps: float,
        p: float = 2.0,
    ):
        super().__init__(in_keys, eps, p)
        self.embedding = embedding

    def states(self, tensordict: TensorDictBase) -> torch.Tensor:
        flat = [
            value.reshape(tensordict.batch_size.numel(), *value.shape[tensordict.ndim :])
            for value in self._read(tensordict)
        ]
        with torch.no_grad():
            embedded = self.embedding(*flat)
        if embedded.ndim != 2 or embedded.shape[0] != tensordict.batch_size.numel():
            raise ValueError(self.EMBEDDING_ERR.format(n=tensordict.batch_size.numel(), shape=tuple(embedded.shape)))
        return embedded.reshape(*tensordict.shape, -1).to(torch.float32)

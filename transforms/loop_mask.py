"""The TorchRL adapter: a transform that attaches Loop-Penalty masks to collected trajectories."""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs import EnvBase, Transform

from .functional import loop_mask, loop_mask_pairwise
from .similarity import KeyedMetric, PairwiseMetric, SimilarityMetric, as_nested_key

__all__ = ["LoopMaskTransform", "metric_loop_mask"]


def metric_states(metric: SimilarityMetric, tensordict: TensorDictBase) -> torch.Tensor:
    """What ``metric`` compares, per step: int64 keys (keyed metrics) or state tensors (pairwise metrics)."""
    if isinstance(metric, KeyedMetric):
        return metric.keys(tensordict)
    if isinstance(metric, PairwiseMetric):
        return metric.states(tensordict)
    raise TypeError(LoopMaskTransform.METRIC_TYPE_ERR.format(metric=type(metric).__name__))


def mask_from_states(
    metric: SimilarityMetric, states: torch.Tensor, done: torch.Tensor, *, chunk_size: int
) -> torch.Tensor:
    """The loop mask of steps whose :func:`metric_states` are ``states`` (episodes delimited by ``done``)."""
    if isinstance(metric, KeyedMetric):
        return loop_mask(states, done)
    return loop_mask_pairwise(states, done, metric.similar, chunk_size=chunk_size)


def metric_loop_mask(
    metric: SimilarityMetric, tensordict: TensorDictBase, done: torch.Tensor, *, chunk_size: int = 256
) -> torch.Tensor:
    """The loop mask of steps ``tensordict`` (shape ``[*B, T]``, episodes delimited by ``done``) under ``metric``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_lp.transforms import ExactMatch
        >>> td = TensorDict({"observation": torch.tensor([0, 1, 0, 2])}, batch_size=[4])
        >>> metric_loop_mask(ExactMatch("observation"), td, torch.tensor([False, False, False, True]))
        tensor([ True, False,  True,  True])
    """
    if tensordict.batch_size.numel() == 0:
        return torch.ones(tensordict.shape, dtype=torch.bool)
    return mask_from_states(metric, metric_states(metric, tensordict), done, chunk_size=chunk_size)


class LoopMaskTransform(Transform):
    """Writes the Loop-Penalty mask phi of every transition of a batch of trajectories.

    ``phi_t`` (``out_key``, shape ``[*batch, 1]`` like ``done``) is True where step t keeps its value target and False
    where t lies strictly inside a loop of its own episode (some i < t < j with ``s_i`` "equal" to ``s_j`` under
    ``metric``). phi needs the whole episode, past and future, so the transform works on collected data, never inside an
    env.

    Three ways to use it, as for any TorchRL trajectory transform:

    - as a collector ``postproc`` (``Collector(..., postproc=t)``), or called directly on a batch: ``t(batch)``;
    - as a replay-buffer transform (``ReplayBuffer(transform=t)``): masks are attached on ``extend``; ``sample()``
      passes the stored masks through and never recomputes them on random transitions;
    - inside a ``Compose`` with other offline transforms.

    Incomplete episodes. A collector with a fixed ``frames_per_batch`` cuts episodes. The transform never emits a mask
    for a transition whose episode has not ended: it holds unfinished tails back per trajectory (read from ``traj_key``)
    and emits them, masked, in a later call once the episode is done (as ``MultiStepTransform`` holds frames back). With
    ``strict=True`` it raises instead. Episodes are delimited by ``done_key``; a row without ``traj_key`` must end every
    episode it holds. Padded batches (``Collector(trajs_per_batch=..., traj_format="padded")``) are read through
    ``("collector", "mask")`` (``set_keys(padding_mask=...)``); padding gets ``phi = False``.

    Bounded state. At most ``max_pending_transitions`` transitions are held back: an env that never signals ``done``
    (no time limit) raises instead of growing memory. Ended trajectory ids are remembered to catch an id that goes
    back to an ended episode; TorchRL collectors hand out increasing ids, every env slot appearing in every batch, so
    an id below every id of the latest batch and of the held-back tails cannot recur and is forgotten. The record
    therefore holds only the episodes that ended while the oldest open trajectory was open.

    Checkpoints. The held-back tails, the record of ended ids and the loop-rate counters are part of ``state_dict()``
    (so of a replay buffer's ``state_dict()`` / ``dumps()``): a transform restored mid-episode masks the continued
    episode with its prefix.

    Output layout. A self-contained batch (nothing held back from earlier calls, nothing left unfinished) keeps its
    order, and its shape if it is flat ``[N]``, padded (rows of whole trajectories) or without trajectory ids. Otherwise
    the output is the flat ``[N']`` batch of the transitions whose episodes ended, grouped by trajectory id and in time
    order within a trajectory; rows ``[B, T]`` cut by ``frames_per_batch`` come out flat even when self-contained, so
    that every batch of a collector has one layout (a replay buffer's storage takes the first one's). With nothing to
    emit, the replay-buffer path stores nothing and a direct call returns an empty batch.

    Args:
        metric (SimilarityMetric): when two states are the same (:class:`~torchrl_lp.transforms.ExactMatch`,
            :class:`~torchrl_lp.transforms.GridCell`, :class:`~torchrl_lp.transforms.EpsilonBall`, or your own).

    Keyword Args:
        out_key (NestedKey): where phi is written. Default ``"loop_mask"``.
        done_key (NestedKey): the episode-end flag. Default ``("next", "done")``.
        traj_key (NestedKey): the trajectory id written by TorchRL collectors. Default ``("collector", "traj_ids")``.
        strict (bool): raise on a batch with an unfinished episode instead of holding it back. Default False.
        dtype (torch.dtype): the dtype of phi, ``torch.bool`` (default) or a floating dtype (1.0 keeps, 0.0 masks).
        chunk_size (int): pairwise metrics compare this many steps with a whole row at once (memory bound).
        padding_key (NestedKey): the padding mask of padded batches. Default ``("collector", "mask")``.
        max_pending_transitions (int): the most transitions held back at once. Default ``1_000_000``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_lp.transforms import ExactMatch, LoopMaskTransform
        >>> t = LoopMaskTransform(ExactMatch("observation"))
        >>> batch = TensorDict(
        ...     {
        ...         "observation": torch.tensor([0, 1, 0, 2]),
        ...         ("next", "done"): torch.tensor([[False], [False], [False], [True]]),
        ...     },
        ...     batch_size=[4],
        ... )
        >>> t(batch)["loop_mask"].squeeze(-1)
        tensor([ True, False,  True,  True])
        >>> t.loop_rate
        0.25
    """

    ENV_ERR = (
        "LoopMaskTransform cannot be placed in an env: phi(s_t) needs the whole episode, past and future. Use it as a "
        "collector postproc, a replay-buffer transform, or call it on collected trajectories."
    )
    MISSING_KEY_ERR = "LoopMaskTransform: the batch has no {what} entry {key!r} (its keys: {keys})."
    DONE_SHAPE_ERR = (
        "LoopMaskTransform: {key!r} must have shape {expected} (the batch shape, optionally with a trailing 1), "
        "got {shape}."
    )
    INCOMPLETE_NO_TRAJ_ERR = (
        "LoopMaskTransform: rows {rows} end with an unfinished episode ({done_key!r} is False at the last step) and "
        "the batch has no trajectory ids {traj_key!r} to join their continuation. Pass complete episodes (e.g. "
        "Collector(trajs_per_batch=...)) or collector output, which carries trajectory ids."
    )
    STRICT_ERR = (
        "LoopMaskTransform(strict=True): trajectories {trajs} have not ended in this batch; their loop masks need the "
        "rest of the episode. Collect whole episodes (Collector(trajs_per_batch=...)) or use strict=False to hold "
        "them back."
    )
    TRAJ_REUSED_ERR = (
        "LoopMaskTransform: trajectory id(s) {trajs} continue after their episode ended (a trajectory id that goes "
        "back to an earlier episode). Every episode needs its own id under {traj_key!r}."
    )
    SAMPLE_WITHOUT_MASK_ERR = (
        "LoopMaskTransform: the replay buffer sampled data without {out_key!r}. Masks are attached on extend() and "
        "never recomputed on sampled (random) transitions: add the transform before extending the buffer."
    )
    PENDING_LIMIT_ERR = (
        "LoopMaskTransform: {pending} transitions of unfinished trajectories {trajs} are held back, more than "
        "max_pending_transitions={limit}. Their envs never signal {done_key!r}: give them a time limit (e.g. "
        "StepCounter(max_steps=...)) or raise max_pending_transitions."
    )
    PENDING_LIMIT_VALUE_ERR = "LoopMaskTransform: max_pending_transitions must be a positive integer, got {value!r}."
    UNKNOWN_KEY_ERR = "LoopMaskTransform.set_keys: unknown key name(s) {names}; accepted: {accepted}."
    METRIC_TYPE_ERR = "LoopMaskTransform: metric must be a KeyedMetric or a PairwiseMetric, got {metric}."
    DTYPE_ERR = "LoopMaskTransform: dtype must be torch.bool or a floating dtype, got {dtype}."

    @dataclass
    class _AcceptedKeys:
        """The keys the transform reads and writes (``set_keys(name=key)``).

        Attributes:
            loop_mask (NestedKey): where phi is written. Defaults to ``"loop_mask"``.
            done (NestedKey): the episode-end flag. Defaults to ``("next", "done")``.
            traj_ids (NestedKey): the trajectory ids. Defaults to ``("collector", "traj_ids")``.
            padding_mask (NestedKey): True on real steps of a padded batch. Defaults to ``("collector", "mask")``.
        """

        loop_mask: NestedKey = "loop_mask"
        done: NestedKey = ("next", "done")
        traj_ids: NestedKey = ("collector", "traj_ids")
        padding_mask: NestedKey = ("collector", "mask")

    def __init__(
        self,
        metric: SimilarityMetric,
        *,
        out_key: NestedKey = "loop_mask",
        done_key: NestedKey = ("next", "done"),
        traj_key: NestedKey = ("collector", "traj_ids"),
        padding_key: NestedKey = ("collector", "mask"),
        strict: bool = False,
        dtype: torch.dtype = torch.bool,
        chunk_size: int = 256,
        max_pending_transitions: int = 1_000_000,
    ):
        if not isinstance(metric, (KeyedMetric, PairwiseMetric)):
            raise TypeError(self.METRIC_TYPE_ERR.format(metric=type(metric).__name__))
        if dtype != torch.bool and not dtype.is_floating_point:
            raise TypeError(self.DTYPE_ERR.format(dtype=dtype))
        if (
            isinstance(max_pending_transitions, bool)
            or not isinstance(max_pending_transitions, int)
            or max_pending_transitions < 1
        ):
            raise ValueError(self.PENDING_LIMIT_VALUE_ERR.format(value=max_pending_transitions))
        super().__init__(in_keys=[], out_keys=[])
        self.metric = metric
        self.tensor_keys = self._AcceptedKeys()
        self.set_keys(loop_mask=out_key, done=done_key, traj_ids=traj_key, padding_mask=padding_key)
        self.strict = strict
        self.dtype = dtype
        self.chunk_size = chunk_size
        self.max_pending_transitions = max_pending_transitions
        self._attaches_on_extend = False
        self.reset_state()

    def set_keys(self, **kwargs: NestedKey) -> LoopMaskTransform:
        """Sets the keys named in :class:`_AcceptedKeys` (``loop_mask``, ``done``, ``traj_ids``, ``padding_mask``)."""
        accepted = [field.name for field in fields(self._AcceptedKeys)]
        unknown = sorted(set(kwargs) - set(accepted))
        if unknown:
            raise ValueError(self.UNKNOWN_KEY_ERR.format(names=unknown, accepted=accepted))
        for name, key in kwargs.items():
            setattr(self.tensor_keys, name, as_nested_key(key))
        self.in_keys = [*self.metric.in_keys, self.done_key]
        self.out_keys = [self.out_key]
        return self

    @property
    def out_key(self) -> NestedKey:
        return self.tensor_keys.loop_mask

    @property
    def done_key(self) -> NestedKey:
        return self.tensor_keys.done

    @property
    def traj_key(self) -> NestedKey:
        return self.tensor_keys.traj_ids

    @property
    def padding_key(self) -> NestedKey:
        return self.tensor_keys.padding_mask

    # -- where it may live -------------------------------------------------------------------------------------------
    def set_container(self, container) -> None:
        # Walk the Compose chain by hand: Transform.container fails on a Compose that has no container yet.
        holder = container
        while isinstance(holder, Transform):
            ref = holder.__dict__.get("_container")
            holder = ref() if ref is not None else None
        if isinstance(holder, EnvBase):
            raise ValueError(self.ENV_ERR)
        super().set_container(container)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise ValueError(self.ENV_ERR)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        raise ValueError(self.ENV_ERR)

    # -- the three entry points ---------------------------------------------------------------------------------------
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Attaches masks (collector postproc, direct call, ``Compose``); passes replay-buffer samples through."""
        if self.out_key in tensordict.keys(True):
            return tensordict
        if self._attaches_on_extend:
            raise KeyError(self.SAMPLE_WITHOUT_MASK_ERR.format(out_key=self.out_key))
        return self._attach(tensordict)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase | None:
        """Replay-buffer ``extend``: attaches masks; returns None (nothing stored) while every episode is unfinished."""
        self._attaches_on_extend = True
        if self.out_key in tensordict.keys(True):
            return tensordict
        out = self._attach(tensordict)
        return out if out.batch_size.numel() else None

    # -- state -------------------------------------------------------------------------------------------------------
    @property
    def pending_transitions(self) -> int:
        """Transitions held back because their episode has not ended yet."""
        return 0 if self._held is None else self._held.batch_size.numel()

    @property
    def loop_rate(self) -> float:
        """Fraction of masked steps among all transitions emitted so far (NaN before any)."""
        if self.processed_transitions == 0:
            return float("nan")
        return self.masked_transitions / self.processed_transitions

    def reset_state(self) -> None:
        """Drops held-back tails, the record of ended trajectories and the loop-rate counters."""
        self._held = None
        self._ended_ids = torch.zeros(0, dtype=torch.int64)  # sorted, bounded (see "Bounded state")
        self.processed_transitions = 0
        self.masked_transitions = 0
        self.last_loop_rate = float("nan")

    @property
    def remembered_ended_ids(self) -> int:
        """How many ended trajectory ids are remembered (bounded: see the class docstring)."""
        return self._ended_ids.numel()

    def _ended_before(self, trajs: torch.Tensor) -> torch.Tensor:
        if not self._ended_ids.numel():
            return torch.zeros_like(trajs, dtype=torch.bool)
        position = torch.searchsorted(self._ended_ids, trajs).clamp_max(self._ended_ids.numel() - 1)
        return self._ended_ids[position] == trajs

    def _record_ended(self, ended: torch.Tensor, stream_trajs: torch.Tensor) -> None:
        """Adds the ids that ended, and forgets those below every id of this stream (they cannot recur)."""
        record = torch.cat([self._ended_ids, ended]).unique()  # sorted
        self._ended_ids = record[record >= stream_trajs.min()]

    # -- checkpoints: nn.Module hooks, so that Compose and replay buffers carry the state along ------------------------
    _STATE = ("ended_ids", "processed_transitions", "masked_transitions", "pending_size")
    _PENDING = "pending."

    def _save_to_state_dict(self, destination, prefix, keep_vars) -> None:
        super()._save_to_state_dict(destination, prefix, keep_vars)
        destination[prefix + "ended_ids"] = self._ended_ids.clone()
        destination[prefix + "processed_transitions"] = torch.tensor(self.processed_transitions)
        destination[prefix + "masked_transitions"] = torch.tensor(self.masked_transitions)
        destination[prefix + "pending_size"] = torch.tensor(self.pending_transitions)
        if self._held is not None:
            for key, value in self._held.flatten_keys(".").items():
                destination[prefix + self._PENDING + key] = value.clone()

    def _load_from_state_dict(
        self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys, error_msgs
    ) -> None:
        super()._load_from_state_dict(
            state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys, error_msgs
        )
        mine = {*(prefix + name for name in self._STATE)}
        pending = {
            key[len(prefix + self._PENDING) :]: key for key in state_dict if key.startswith(prefix + self._PENDING)
        }
        unexpected_keys[:] = [
            key for key in unexpected_keys if key not in mine and not key.startswith(prefix + self._PENDING)
        ]
        absent = sorted(mine - set(state_dict))
        if absent:
            missing_keys.extend(absent)
            return
        self._ended_ids = state_dict[prefix + "ended_ids"].clone()
        self.processed_transitions = int(state_dict[prefix + "processed_transitions"])
        self.masked_transitions = int(state_dict[prefix + "masked_transitions"])
        size = int(state_dict[prefix + "pending_size"])
        self._held = None
        if size:
            flat = TensorDict({name: state_dict[key].clone() for name, key in pending.items()}, batch_size=[size])
            self._held = flat.unflatten_keys(".")

    # -- the work ----------------------------------------------------------------------------------------------------
    def _attach(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = set(tensordict.keys(True))
        if self.done_key not in keys:
            raise KeyError(self.MISSING_KEY_ERR.format(what="done", key=self.done_key, keys=sorted(map(str, keys))))
        if tensordict.ndim == 0:
            raise ValueError(
                self.DONE_SHAPE_ERR.format(key="batch", expected="[N] or [B, T]", shape="[] (a single step)")
            )
        if tensordict.batch_size.numel() == 0:
            return self._write(tensordict, torch.ones(tensordict.shape, dtype=torch.bool))
        if self.traj_key not in keys:
            return self._attach_rows(tensordict)
        return self._attach_trajectories(tensordict)

    def _done(self, tensordict: TensorDictBase) -> torch.Tensor:
        done = tensordict.get(self.done_key)
        if done.shape == (*tensordict.shape, 1):
            done = done.squeeze(-1)
        if done.shape != tensordict.shape:
            raise ValueError(
                self.DONE_SHAPE_ERR.format(key=self.done_key, expected=[*tensordict.shape], shape=list(done.shape))
            )
        return done.bool()

    def _write(
        self, tensordict: TensorDictBase, phi: torch.Tensor, counted: torch.Tensor | None = None
    ) -> TensorDictBase:
        """Sets phi (shape ``tensordict.shape``) and updates the loop-rate counters over the ``counted`` steps."""
        counted_phi = phi if counted is None else phi[counted]
        emitted = counted_phi.numel()
        masked = int((~counted_phi).sum())
        self.processed_transitions += emitted
        self.masked_transitions += masked
        self.last_loop_rate = masked / emitted if emitted else float("nan")
        tensordict.set(self.out_key, phi.to(self.dtype).unsqueeze(-1))
        return tensordict

    def _attach_rows(self, tensordict: TensorDictBase) -> TensorDictBase:
        """No trajectory ids: every row ``[..., T]`` is self-contained and must end its last episode."""
        done = self._done(tensordict)
        if done.numel() and not done[..., -1].all():
            rows = (~done[..., -1]).reshape(-1).nonzero().squeeze(-1).tolist()
            raise ValueError(
                self.INCOMPLETE_NO_TRAJ_ERR.format(rows=rows[:10], done_key=self.done_key, traj_key=self.traj_key)
            )
        return self._write(tensordict, metric_loop_mask(self.metric, tensordict, done, chunk_size=self.chunk_size))

    def _attach_trajectories(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Collector output: join held-back tails by trajectory id, emit ended episodes, hold the rest back.

        The grouping works on index tensors; the TensorDict itself is indexed at most twice (what is emitted, what is
        held), and not at all for a self-contained batch, since collector batches carry many entries."""
        self._done(tensordict)  # validates the shape before anything is held
        stream = tensordict.reshape(-1)
        source_index = torch.arange(stream.batch_size.numel())
        padding_mask = stream.get(self.padding_key, None)
        if padding_mask is not None:
            source_index = source_index[padding_mask.reshape(-1).bool()]
            stream = stream[source_index]
        prepended = self._held is not None
        if prepended:
            stream = torch.cat([self._held, stream], 0)
        elif not stream.batch_size.numel():  # padding only: nothing to mask or hold, phi False everywhere
            nothing = torch.zeros(tensordict.shape, dtype=torch.bool)
            return self._write(tensordict, nothing, counted=nothing)
        trajs = stream.get(self.traj_key).reshape(-1).to(torch.int64)
        reused = self._ended_before(trajs)
        if reused.any():
            raise ValueError(
                self.TRAJ_REUSED_ERR.format(trajs=trajs[reused].unique()[:10].tolist(), traj_key=self.traj_key)
            )
        order = torch.sort(trajs, stable=True).indices  # groups each trajectory, time order kept within it
        trajs, done = trajs[order], self._done(stream)[order]
        last_of_traj = torch.ones_like(done)
        last_of_traj[:-1] = trajs[1:] != trajs[:-1]
        if (done & ~last_of_traj).any():
            raise ValueError(
                self.TRAJ_REUSED_ERR.format(
                    trajs=trajs[done & ~last_of_traj].unique()[:10].tolist(), traj_key=self.traj_key
                )
            )
        traj_group = torch.cumsum(torch.cat([torch.zeros(1, dtype=torch.int64), last_of_traj[:-1].long()]), 0)
        ended = done[last_of_traj][traj_group]
        if self.strict and not ended.all():
            raise ValueError(self.STRICT_ERR.format(trajs=trajs[~ended].unique()[:10].tolist()))
        emitted_index, held_index = order[ended], order[~ended]
        states = metric_states(self.metric, stream)  # one call over every step, so keys agree across episodes
        phi = mask_from_states(self.metric, states[emitted_index], done[ended], chunk_size=self.chunk_size)
        if held_index.numel() > self.max_pending_transitions:
            raise RuntimeError(
                self.PENDING_LIMIT_ERR.format(
                    pending=held_index.numel(),
                    trajs=trajs[~ended].unique()[:10].tolist(),
                    limit=self.max_pending_transitions,
                    done_key=self.done_key,
                )
            )
        self._record_ended(trajs[ended & last_of_traj], trajs)
        self._held = stream[held_index] if held_index.numel() else None
        if prepended or held_index.numel():
            return self._write(stream[emitted_index], phi)
        # Self-contained: scatter back into the caller's order; padding keeps phi False.
        full_phi = torch.zeros(tensordict.batch_size.numel(), dtype=torch.bool)
        full_phi[source_index[emitted_index]] = phi
        if padding_mask is None:  # rows cut by frames_per_batch: flat, like the batches that hold tails back
            return self._write(tensordict.reshape(-1), full_phi)  # a flat batch: itself
        return self._write(
            tensordict, full_phi.reshape(tensordict.shape), padding_mask.reshape(tensordict.shape).bool()
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}(metric={self.metric!r}, out_key={self.out_key!r}, strict={self.strict})"

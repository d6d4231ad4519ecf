"""Atomic, rotated checkpoints that load with ``torch.load(weights_only=True)`` on any machine (tensors land on the CPU
unless asked otherwise), the RNG state a resumed run needs, and the lock that keeps two runs out of one run
directory."""

from __future__ import annotations

import fcntl
import logging
import os
import random
import socket
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torchrl_lp.training.run_dir import LOCK_FILE

__all__ = [
    "CheckpointError",
    "RunDirLock",
    "check_writable",
    "load_checkpoint",
    "load_resumable_checkpoint",
    "previous_checkpoint",
    "rng_state",
    "save_checkpoint",
    "seed_everything",
    "set_rng_state",
]

log = logging.getLogger(__name__)

MISSING_ERR = "No checkpoint at {path}: resume=true needs a run directory that holds one (hydra.run.dir=<earlier run>)."
CORRUPT_ERR = "Checkpoint {path} cannot be read ({reason}): the file is truncated or corrupted. {remedy}"
CORRUPT_REMEDY_PREVIOUS = (
    "resume=true falls back to the previous checkpoint {previous}; delete {path} to use it by hand."
)
CORRUPT_REMEDY_NONE = "There is no previous checkpoint ({previous}): start the run again in a fresh directory."
FALLBACK_WARNING = (
    "Checkpoint {path} cannot be read ({reason}); resuming from the previous checkpoint {previous} instead."
)
WRITE_ERR = (
    "Could not write checkpoint {path} ({reason}). The last good checkpoint is untouched; free disk space or fix the "
    "permissions of {folder}, then rerun with resume=true."
)
UNWRITABLE_ERR = "Run directory {path} is not writable ({reason}): fix its permissions or choose another hydra.run.dir."
STALE_LOCK_WARNING = "Taking over the stale lock {lock} of a run that is gone (pid {pid} on host {host})."


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be read or written; the message names the file and what to do."""


def previous_checkpoint(path: str | Path) -> Path:
    """Where :func:`save_checkpoint` keeps the checkpoint before ``path``: ``checkpoint.pt`` ->
    ``checkpoint.prev.pt``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.prev{path.suffix}")


def seed_everything(seed: int) -> None:
    """Seeds Python, NumPy and torch (the sources of exploration and initialisation)."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def rng_state() -> dict[str, Any]:
    """The global RNG states as plain tensors and ints, so that ``weights_only=True`` can load them."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {
            "kind": kind,
            "keys": torch.from_numpy(keys.astype(np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached": float(cached),
        },
        "python": random.getstate(),
    }


def set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    numpy_state = state["numpy"]
    np.random.set_state(
        (
            numpy_state["kind"],
            numpy_state["keys"].numpy().astype(np.uint32),
            numpy_state["pos"],
            numpy_state["has_gauss"],
            numpy_state["cached"],
        )
    )
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))


def save_checkpoint(state: dict[str, Any], path: str | Path) -> Path:
    """Writes ``state`` to ``path`` atomically and keeps the checkpoint it replaces as :func:`previous_checkpoint`.

    The new checkpoint goes to a temporary file in the same folder, flushed to disk; then the old one is renamed to
    ``*.prev.pt`` and the new one into place. A run killed at any point leaves a loadable checkpoint (``path`` or the
    previous one); a failed write (full disk) leaves both untouched and raises :class:`CheckpointError`.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as err:
        raise CheckpointError(WRITE_ERR.format(path=path, reason=err, folder=path.parent)) from err
    try:
        with os.fdopen(handle, "wb") as file:
            torch.save(state, file)
            file.flush()
            os.fsync(file.fileno())
        if path.exists():
            os.replace(path, previous_checkpoint(path))
        os.replace(tmp, path)
    except OSError as err:
        Path(tmp).unlink(missing_ok=True)
        raise CheckpointError(WRITE_ERR.format(path=path, reason=err, folder=path.parent)) from err
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


MapLocation = str | torch.device | None  # torch.load's map_location (a device; None: where the tensors were saved)


def _read(path: Path, map_location: MapLocation) -> dict[str, Any]:
    try:
        return torch.load(path, weights_only=True, map_location=map_location)
    except Exception as err:  # truncated zip, bad pickle, wrong magic: torch raises several types
        previous = previous_checkpoint(path)
        remedy = CORRUPT_REMEDY_PREVIOUS if previous.is_file() else CORRUPT_REMEDY_NONE
        raise CheckpointError(
            CORRUPT_ERR.format(path=path, reason=_reason(err), remedy=remedy.format(path=path, previous=previous))
        ) from err


def _reason(err: BaseException) -> str:
    return f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"


def load_checkpoint(path: str | Path, *, map_location: MapLocation = "cpu") -> dict[str, Any]:
    """Loads a checkpoint written by :func:`save_checkpoint` with ``weights_only=True`` (no arbitrary unpickling).

    Keyword Args:
        map_location: where the tensors land (``torch.load``'s argument). The CPU by default, so that a run saved on a
            GPU loads on a machine without one; ``load_state_dict`` then copies them to the module's own device.

    Raises:
        FileNotFoundError: no file at ``path``. CheckpointError: the file is truncated or corrupted.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(MISSING_ERR.format(path=path))
    return _read(path, map_location)


def load_resumable_checkpoint(path: str | Path, *, map_location: MapLocation = "cpu") -> dict[str, Any]:
    """:func:`load_checkpoint`, falling back (with a warning) to the previous checkpoint when ``path`` is unreadable
    or missing."""
    path, previous = Path(path), previous_checkpoint(path)
    try:
        return load_checkpoint(path, map_location=map_location)
    except (FileNotFoundError, CheckpointError) as err:
        if not previous.is_file():
            raise
        log.warning(FALLBACK_WARNING.format(path=path, reason=_reason(err.__cause__ or err), previous=previous))
        return _read(previous, map_location)


def check_writable(run_dir: str | Path) -> Path:
    """Creates ``run_dir`` if needed and checks that a file can be written there, before any training starts."""
    run_dir = Path(run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=run_dir) as probe:
            probe.write(b"probe")
            probe.flush()
            os.fsync(probe.fileno())
    except OSError as err:
        raise PermissionError(UNWRITABLE_ERR.format(path=run_dir, reason=err)) from err
    return run_dir


class RunDirLock:
    """An exclusive lock on a run directory (``run.lock``: ``fcntl.flock`` plus the holder's pid and host).

    The kernel releases a flock when its holder dies, so the lock of a killed run is stale by construction: the next
    run takes it over (and logs the pid and host it replaces). A run started while another holds it is refused.

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as run_dir, RunDirLock(run_dir):
        ...     RunDirLock(run_dir).acquire()
        Traceback (most recent call last):
        ...
        RuntimeError: Run directory ... is in use by another run ...
    """

    LOCKED_ERR = (
        "Run directory {path} is in use by another run (pid {pid} on host {host}, lock file {lock}). Wait for it to "
        "finish, or choose another hydra.run.dir."
    )

    FILE = LOCK_FILE

    def __init__(self, run_dir: str | Path):
        self.path = Path(run_dir) / self.FILE
        self._file = None

    def acquire(self) -> RunDirLock:
        file = open(self.path, "a+")
        try:
            fcntl.flock(file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid, host = self._holder(file)
            file.close()
            raise RuntimeError(
                self.LOCKED_ERR.format(path=self.path.parent, pid=pid, host=host, lock=self.path)
            ) from None
        pid, host = self._holder(file)
        if pid != "?":
            log.warning(STALE_LOCK_WARNING.format(lock=self.path, pid=pid, host=host))
        file.seek(0)
        file.truncate()
        file.write(f"{os.getpid()} {socket.gethostname()}\n")
        file.flush()
        self._file = file
        return self

    def release(self) -> None:
        if self._file is not None:
            self._file.seek(0)
            self._file.truncate()  # an empty lock file: nobody to take over from
            fcntl.flock(self._file, fcntl.LOCK_UN)
            self._file.close()
            self._file = None

    @staticmethod
    def _holder(file) -> tuple[str, str]:
        file.seek(0)
        fields = file.read().split()
        return (fields[0], fields[1]) if len(fields) == 2 else ("?", "?")

    def __enter__(self) -> RunDirLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()

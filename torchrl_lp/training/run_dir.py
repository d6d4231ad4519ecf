"""The run directory's rule: one run per directory, and a finished run is never touched by a later command.

A run writes ``config.yaml``, ``checkpoint.pt``, ``results.json``, its logger's folder and plots into its directory.
:func:`claim_run_dir` accepts an absent or empty directory, a directory to resume (``resume=true``), or one to replace
(``overwrite=true``, only when it holds a run's files), and refuses anything else before a single file is written.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from torchrl_lp.training.checkpoint import RunDirLock

__all__ = ["RUN_MARKERS", "claim_run_dir"]

RUN_MARKERS = ("config.yaml", "checkpoint.pt", "results.json")  # the files every run writes first or last
NOT_EMPTY_ERR = (
    "Run directory {run_dir} is not empty (it holds {entries}); nothing in it was changed. Pass resume=true to continue "
    "its run from checkpoint.pt, overwrite=true to delete it and start again, or give this run another directory "
    "(hydra.run.dir=<dir>, or change an override: each override set gets its own directory)."
)
BOTH_ERR = "resume=true and overwrite=true contradict each other: resume continues the run in {run_dir}, overwrite deletes it."
NOT_A_RUN_ERR = (
    "overwrite=true refuses to delete {run_dir}: it holds none of a run's files ({markers}), so it is not a run directory."
)


def claim_run_dir(run_dir: str | Path, *, resume: bool, overwrite: bool) -> Path:
    """Checks that a run may write into ``run_dir`` and returns it, created (emptied first with ``overwrite``).

    Args:
        run_dir: the run's directory.

    Keyword Args:
        resume (bool): continue the run already in ``run_dir`` (its checkpoint is checked by the loop).
        overwrite (bool): delete the run already in ``run_dir`` and start again.

    Examples:
        >>> import tempfile
        >>> root = Path(tempfile.mkdtemp())
        >>> claim_run_dir(root / "run", resume=False, overwrite=False).is_dir()
        True
        >>> _ = (root / "run" / "results.json").write_text("{}")
        >>> claim_run_dir(root / "run", resume=False, overwrite=False)
        Traceback (most recent call last):
        ...
        FileExistsError: Run directory ... is not empty (it holds results.json); nothing in it was changed. ...
        >>> sorted(p.name for p in claim_run_dir(root / "run", resume=False, overwrite=True).iterdir())
        []
    """
    run_dir = Path(run_dir)
    if resume and overwrite:
        raise ValueError(BOTH_ERR.format(run_dir=run_dir))
    # The run's own lock file is not a result: it is held by the caller (train() claims the dir under its lock).
    entries = sorted(p.name for p in run_dir.iterdir() if p.name != RunDirLock.FILE) if run_dir.is_dir() else []
    if entries and overwrite:
        if not any((run_dir / marker).exists() for marker in RUN_MARKERS):
            raise FileExistsError(NOT_A_RUN_ERR.format(run_dir=run_dir, markers=", ".join(RUN_MARKERS)))
        for entry in (run_dir / name for name in entries):
            shutil.rmtree(entry) if entry.is_dir() and not entry.is_symlink() else entry.unlink()
    elif entries and not resume:
        shown = ", ".join(entries[:5]) + (f" and {len(entries) - 5} more" if len(entries) > 5 else "")
        raise FileExistsError(NOT_EMPTY_ERR.format(run_dir=run_dir, entries=shown))
    run_dir.mkdir(parents=True, exist_ok=True)
    return run_dir

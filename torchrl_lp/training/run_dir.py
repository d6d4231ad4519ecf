"""The run directory's rule: one run per directory, and a finished run is never touched by a later command.

A run writes ``config.yaml``, ``checkpoint.pt``, ``results.json``, its logger's folder and plots into its directory.
:func:`claim_run_dir` accepts an absent or empty directory, a directory to resume (``resume=true``), or one to replace
(``overwrite=true``, only when it holds a run's files), and refuses anything else before a single file is written.
"""

from __future__ import annotations

import shutil
from pathlib import Path

__all__ = [
    "CHECKPOINT_FILE",
    "CONFIG_FILE",
    "EVALUATION_FILE",
    "LEARNING_CURVE_FILE",
    "LOCK_FILE",
    "Q_VALUES_FILE",
    "RESULTS_FILE",
    "RUN_MARKERS",
    "claim_run_dir",
]

# The names of a run directory's files, here and nowhere else.
CONFIG_FILE = "config.yaml"  # the resolved config, written first
CHECKPOINT_FILE = "checkpoint.pt"  # the latest checkpoint (the one before it: checkpoint.previous_checkpoint)
RESULTS_FILE = "results.json"  # written last: a run with it is finished
LEARNING_CURVE_FILE = "learning_curve.png"
Q_VALUES_FILE = "q_values.png"  # a tabular run's learned values, where the env's layout can be drawn
EVALUATION_FILE = "evaluate.json"  # recipes/evaluate.py's evaluation of the checkpoint
LOCK_FILE = "run.lock"  # held by the run that is using the directory
RUN_MARKERS = (CONFIG_FILE, CHECKPOINT_FILE, RESULTS_FILE)  # the files every run writes first or last
NOT_EMPTY_ERR = (
    "Run directory {run_dir} is not empty (it holds {entries}); nothing in it was changed. Pass resume=true to "
    "continue its run from checkpoint.pt, overwrite=true to delete it and start again, or give this run another "
    "directory "
    "(hydra.run.dir=<dir>, or change an override: each override set gets its own directory)."
)
BOTH_ERR = (
    "resume=true and overwrite=true contradict each other: resume continues the run in {run_dir}, overwrite deletes it."
)
NOT_A_RUN_ERR = (
    "overwrite=true refuses to delete {run_dir}: it holds none of a run's files ({markers}), so it is not a run "
    "directory."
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
    entries = sorted(p.name for p in run_dir.iterdir() if p.name != LOCK_FILE) if run_dir.is_dir() else []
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

"""Where a run came from: the commit of the code, whether its tree was dirty, the versions of the stack, the command
line and the start time, written into every ``results.json`` (``provenance``) and every seed file of the cliff study.

Examples:
    >>> provenance = run_provenance(command=["recipes/train.py", "seed=3"], overrides=["seed=3"])
    >>> sorted(provenance)
    ['command', 'commit', 'dirty', 'overrides', 'package_version', 'started_at', 'versions']
    >>> sorted(provenance["versions"])
    ['gymnasium', 'pybullet', 'python', 'tensordict', 'torch', 'torchrl', 'vizdoom']
    >>> provenance["command"], provenance["overrides"], provenance["package_version"]
    (['recipes/train.py', 'seed=3'], ['seed=3'], '0.1.0')
"""

from __future__ import annotations

import platform
import subprocess
import sys
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf

import torchrl_lp

__all__ = ["DISTRIBUTIONS", "package_root", "run_provenance", "with_resume"]

#: The distributions whose versions a run records (``None`` for one not installed), besides Python's own.
DISTRIBUTIONS = ("torch", "torchrl", "tensordict", "gymnasium", "vizdoom", "pybullet")
GIT_TIMEOUT_S = 5.0  # a hung git (a network file system, a lock) costs a run at most this, and gives None


def package_root() -> Path:
    """The folder holding the imported ``torchrl_lp`` package: a checkout's root, or ``site-packages`` for a wheel."""
    return Path(torchrl_lp.__file__).resolve().parents[1]


def _git(root: Path, *args: str) -> str | None:
    """``git -C root *args``'s output, or None where git is missing, fails or hangs."""
    try:
        done = subprocess.run(
            ["git", "-C", str(root), *args], capture_output=True, text=True, timeout=GIT_TIMEOUT_S, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout if done.returncode == 0 else None


#: The published-run tree (``docs/runs``): results, not code; what changes there does not make a run's code dirty.
PUBLISHED_RUNS = "docs/runs"


def _commit_and_dirty(root: Path) -> tuple[str | None, bool | None]:
    """``root``'s ``HEAD`` commit and whether a tracked file differs from it, staged or not; (None, None) unless
    ``root`` is the top of a git work tree with a commit (a wheel in ``site-packages`` inside some repository's
    ``.venv`` is not that repository's code). Untracked files (run outputs, notes) do not make the tree dirty, nor do
    changes under :data:`PUBLISHED_RUNS` (a sweep publishes each finished row there while its next rows run)."""
    found = _git(root, "rev-parse", "--show-toplevel", "HEAD")
    if found is None or Path(found.splitlines()[0]).resolve() != root.resolve():
        return None, None
    status = _git(root, "status", "--porcelain", "--untracked-files=no", "--", ".", f":(exclude){PUBLISHED_RUNS}")
    return found.splitlines()[1], None if status is None else bool(status.strip())


def _version(distribution: str) -> str | None:
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return None


def run_provenance(
    *,
    command: list[str] | None = None,
    overrides: list[str] | None = None,
    run_dir: str | Path | None = None,
    root: str | Path | None = None,
) -> dict[str, Any]:
    """The provenance of a run started now, as plain JSON types (a checkpoint loads it with ``weights_only=True``).

    Keys: ``commit`` (``git rev-parse HEAD``) and ``dirty`` (a tracked file changed, untracked files ignored) of the
    checkout the package was imported from, both None outside a git work tree (an installed wheel, no git binary);
    ``package_version``; ``versions`` (``python`` and each of :data:`DISTRIBUTIONS`); ``command``; ``overrides``;
    ``started_at`` (UTC, ISO 8601).

    Keyword Args:
        command: the command line; ``sys.argv`` by default.
        overrides: the hydra overrides; by default those of the hydra job whose output directory is ``run_dir``
            (``HydraConfig.get().overrides.task``), else None: a run that a hydra job starts in another directory
            (a test, a notebook, a sweep driver) is not that job and gets no overrides of its.
        run_dir: the run's directory, to find its hydra job.
        root: the checkout to read the commit of; the package's own (:func:`package_root`) by default.

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as folder:  # no repository there
        ...     outside = run_provenance(root=folder)
        >>> outside["commit"], outside["dirty"]
        (None, None)
    """
    commit, dirty = _commit_and_dirty(Path(root) if root is not None else package_root())
    if overrides is None and run_dir is not None and HydraConfig.initialized():
        job = HydraConfig.get()  # a config composed without a job (hydra.compose) has no output directory
        if (
            not OmegaConf.is_missing(job.runtime, "output_dir")
            and Path(job.runtime.output_dir).resolve() == Path(run_dir).resolve()
        ):
            overrides = job.overrides.task
    return {
        "commit": commit,
        "dirty": dirty,
        "package_version": torchrl_lp.__version__,
        "versions": {"python": platform.python_version(), **{name: _version(name) for name in DISTRIBUTIONS}},
        "command": list(sys.argv if command is None else command),
        "overrides": None if overrides is None else [str(override) for override in overrides],
        "started_at": datetime.now(timezone.utc).isoformat(),
    }


def with_resume(first: dict[str, Any] | None, start: dict[str, Any]) -> dict[str, Any]:
    """The provenance of a resumed run: its first start's (``first``, from the checkpoint) with this start appended to
    ``resumed``. A checkpoint written before provenance was recorded gives ``first=None``: its fields are unknown.

    Examples:
        >>> first = {"commit": "a1", "started_at": "t0"}
        >>> twice = with_resume(with_resume(first, {"commit": "b2", "started_at": "t1"}), {"commit": "c3"})
        >>> twice["commit"], [start["commit"] for start in twice["resumed"]]
        ('a1', ['b2', 'c3'])
        >>> with_resume(None, {"commit": "b2"})
        {'commit': None, 'resumed': [{'commit': 'b2'}]}
    """
    first = dict.fromkeys(start) if first is None else first
    return {**first, "resumed": [*first.get("resumed", []), start]}

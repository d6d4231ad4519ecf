"""The scratch directory of a ViZDoom env whose process was killed (SIGKILL: no ``close()``, no finaliser) is removed
when the next env starts; those of living envs, and directories without a lock, are kept."""

import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

from torchrl_lp.envs.doom.env import SCRATCH_LOCK, SCRATCH_PREFIX, DoomTwoRoutesEnv, remove_stale_scratch_dirs

ROOT = Path(__file__).resolve().parents[1]
HOLD_AN_ENV = """
import time
from torchrl_lp.envs.doom.env import DoomTwoRoutesEnv
env = DoomTwoRoutesEnv()
print(env.scratch_dir, flush=True)
time.sleep(600)
"""


def killed_env_scratch_dir(root: Path) -> Path:
    """The scratch directory of an env in a process killed by SIGKILL, with its engine (the whole session)."""
    process = subprocess.Popen(
        [sys.executable, "-c", HOLD_AN_ENV],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env={**os.environ, "TMPDIR": str(root)},
        start_new_session=True,
    )
    try:
        line = process.stdout.readline().strip()
        assert line, process.communicate(timeout=60)[1][-3000:]
    finally:
        os.killpg(process.pid, signal.SIGKILL)
        process.communicate()
    return Path(line)


def test_a_killed_runs_scratch_dir_is_removed_when_the_next_env_starts(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # this test's envs (and their sweeps) live under tmp_path
    unlocked = tmp_path / f"{SCRATCH_PREFIX}earlier_version"  # no lock file: maybe a running env of an earlier version
    unlocked.mkdir()
    leftover = killed_env_scratch_dir(tmp_path)
    assert leftover.parent == tmp_path and (leftover / SCRATCH_LOCK).is_file() and any(leftover.glob("*.wad"))
    live = DoomTwoRoutesEnv()
    try:
        assert not leftover.exists() and Path(live.scratch_dir).is_dir() and unlocked.is_dir()
        second = DoomTwoRoutesEnv()  # its sweep finds the first env's lock held
        assert Path(live.scratch_dir).is_dir() and remove_stale_scratch_dirs() == []
        second.close()
    finally:
        live.close()
    assert sorted(tmp_path.iterdir()) == [unlocked]

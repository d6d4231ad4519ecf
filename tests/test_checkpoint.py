"""Faults around the run directory on the real cliff runs: broken checkpoints, two runs at once, unwritable or full
disks."""

import errno
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from datetime import datetime

import pytest
import torch
from conftest import without_wall_time
from test_training import config

from torchrl_lp.training import load_checkpoint, train
from torchrl_lp.training.checkpoint import CheckpointError, RunDirLock, previous_checkpoint

# 40 episodes / 4 envs = 10 iterations; checkpoints after iterations 4, 8 and 10.
ARGS = ["algo=ql_lp", "seed=2", "checkpoint.every=4", "plots=false"]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """An uninterrupted run of ``ARGS``: its directory and results (a test that changes it works on a copy)."""
    run_dir = tmp_path_factory.mktemp("finished")
    return run_dir, train(config(*ARGS), run_dir)


def corrupt(path, how):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2] if how == "truncated" else bytes(reversed(data)))


@pytest.mark.parametrize("how", ["truncated", "garbled"])
def test_broken_checkpoint_names_the_file_and_resume_falls_back_to_the_previous_one(
    how, finished_run, tmp_path, caplog
):
    finished, reference = finished_run
    shutil.copytree(finished, tmp_path, dirs_exist_ok=True)
    checkpoint = tmp_path / "checkpoint.pt"
    assert (
        load_checkpoint(previous_checkpoint(checkpoint))["iteration"] == 8
        and load_checkpoint(checkpoint)["iteration"] == 10
    )
    corrupt(checkpoint, how)
    with pytest.raises(
        CheckpointError,
        match=rf"Checkpoint {checkpoint} cannot be read .*truncated or corrupted.*"
        rf"falls back to the previous checkpoint .*checkpoint.prev.pt",
    ):
        load_checkpoint(checkpoint)
    with caplog.at_level(logging.WARNING):
        resumed = train(config(*ARGS, "resume=true"), tmp_path)
    assert "resuming from the previous checkpoint" in caplog.text and "checkpoint.prev.pt" in caplog.text
    assert without_wall_time(resumed["history"]) == without_wall_time(reference["history"])  # iterations 9, 10 replayed
    assert resumed["q_table"] == reference["q_table"] and load_checkpoint(checkpoint)["iteration"] == 10


def test_broken_checkpoint_without_a_previous_one_says_to_start_again(tmp_path):
    train(config(*ARGS, "checkpoint.every=100"), tmp_path)  # one checkpoint, at the end
    assert not previous_checkpoint(tmp_path / "checkpoint.pt").exists()
    corrupt(tmp_path / "checkpoint.pt", "truncated")
    with pytest.raises(CheckpointError, match=r"no previous checkpoint .*start the run again in a fresh directory"):
        train(config(*ARGS, "resume=true"), tmp_path)


HOLD_LOCK = textwrap.dedent("""
    import sys, time
    from torchrl_lp.training.checkpoint import RunDirLock
    lock = RunDirLock(sys.argv[1]).acquire()
    print("locked", flush=True)
    time.sleep(120)
""")


def test_second_run_on_a_directory_is_refused_and_a_killed_runs_lock_is_taken_over(tmp_path, caplog):
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD_LOCK, str(tmp_path)],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(RuntimeError, match=rf"in use by another run \(pid {holder.pid} on host .*\)"):
            train(config(*ARGS), tmp_path)
        assert not (tmp_path / "checkpoint.pt").exists()
        (tmp_path / "results.json").write_text("the other run's")
        with pytest.raises(
            RuntimeError, match="in use by another run"
        ):  # overwrite=true deletes nothing under a live lock
            train(config(*ARGS, "overwrite=true"), tmp_path)
        assert (tmp_path / "results.json").read_text() == "the other run's"
        (tmp_path / "results.json").unlink()
    finally:
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait()
    assert str(holder.pid) in (tmp_path / "run.lock").read_text(), (
        "the killed run's lock file is gone: nothing is stale"
    )
    with caplog.at_level(logging.WARNING):
        train(config(*ARGS), tmp_path)
    assert f"stale lock {tmp_path / 'run.lock'} of a run that is gone (pid {holder.pid}" in caplog.text
    assert (tmp_path / "run.lock").read_text() == "", "a finished run leaves its lock free"
    with RunDirLock(tmp_path):  # the lock is released after the run: it can be taken again
        pass


def test_unwritable_run_directory_fails_before_training(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    with pytest.raises(
        PermissionError, match=rf"Run directory {blocker / 'run'} is not writable .*choose another hydra.run.dir"
    ):
        train(config(*ARGS), blocker / "run")


def test_full_disk_at_a_checkpoint_is_a_clear_error_and_the_last_good_checkpoint_survives(
    finished_run, tmp_path, monkeypatch
):
    real_save, saves = torch.save, []

    def disk_full_on_the_second_checkpoint(obj, file, *args, **kwargs):
        saves.append(1)
        if len(saves) == 2:  # half the bytes reach the disk, then it is full
            file.write(b"\0" * 512)
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_save(obj, file, *args, **kwargs)

    monkeypatch.setattr(torch, "save", disk_full_on_the_second_checkpoint)
    with pytest.raises(
        CheckpointError,
        match=rf"Could not write checkpoint {tmp_path / 'checkpoint.pt'} .*No space left on device.*"
        rf"rerun with resume=true",
    ):
        train(config(*ARGS), tmp_path)
    monkeypatch.setattr(torch, "save", real_save)
    assert load_checkpoint(tmp_path / "checkpoint.pt")["iteration"] == 4
    assert sorted(p.name for p in tmp_path.glob(".checkpoint*")) == [], "the failed write left a temporary file"
    first = load_checkpoint(tmp_path / "checkpoint.pt")["provenance"]
    resumed = train(config(*ARGS, "resume=true"), tmp_path)
    reference = finished_run[1]
    assert without_wall_time(resumed["history"]) == without_wall_time(reference["history"])
    written = json.loads((tmp_path / "results.json").read_text())
    assert written["q_table"] == reference["q_table"]
    (restart,) = written["provenance"]["resumed"]  # the first start's provenance, with the resumed start listed
    assert written["provenance"] == resumed["provenance"] == {**first, "resumed": [restart]}
    assert restart.keys() == first.keys() and restart["commit"] == first["commit"] == reference["provenance"]["commit"]
    assert datetime.fromisoformat(first["started_at"]) < datetime.fromisoformat(restart["started_at"])

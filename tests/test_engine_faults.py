"""Engines that die mid-training, on the real engines: the run stops within seconds with an error naming the env, the
last checkpoint stays loadable, and ``resume=true`` finishes the run."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pybullet
import pytest
from test_training import ROOT, config

from torchrl_lp.training import load_checkpoint, train

pytestmark = pytest.mark.engine

DOOM = [
    "env=doom",
    "algo=mc_lp",
    "env.kwargs.max_steps=30",
    "train.episodes=6",
    "eval.every=1000",
    "eval.episodes=1",
    "eval.num_envs=1",
    "eval.final_episodes=1",
    "eval.final_num_envs=1",
    "checkpoint.every=1",
    "progress=false",
    "plots=false",
]
STOP_WITHIN_S = 30  # generous for a loaded 2-core machine; a hang would run into the test's own deadline


def descendants(pid: int) -> list[int]:
    """Pids of every process below ``pid`` (children, grandchildren, ...), read from /proc."""
    parents = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                parents[int(entry)] = int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    found, frontier = [], [pid]
    while frontier:
        parent = frontier.pop()
        children = [child for child, ppid in parents.items() if ppid == parent]
        found += children
        frontier += children
    return found


def command_name(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return ""


def wait_for(condition, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def train_and_sabotage_after_the_first_checkpoint(cfg, run_dir: Path, sabotage) -> tuple[str, float]:
    """Runs ``train(cfg, run_dir)`` in this process while a thread waits for its first checkpoint and calls
    ``sabotage()`` (true when it broke something). The run must fail: returns its error's text, notes included, and the
    seconds from the sabotage to the failure."""
    sabotaged = []

    def saboteur():
        wait_for(lambda: (run_dir / "checkpoint.pt").exists(), 240, "the first checkpoint")
        if sabotage():
            sabotaged.append(time.monotonic())

    thread = threading.Thread(target=saboteur, daemon=True)
    thread.start()
    with pytest.raises(Exception) as failure:
        train(cfg, run_dir)
    stopped = time.monotonic()
    thread.join(timeout=5)
    assert sabotaged, "the run failed without its sabotage"
    return "\n".join([str(failure.value), *getattr(failure.value, "__notes__", [])]), stopped - sabotaged[0]


@pytest.mark.parametrize("collector", ["sync", pytest.param("multisync", marks=pytest.mark.slow)])
def test_killed_vizdoom_engine_stops_the_run_naming_the_env_and_resume_finishes(collector, tmp_path):
    envs = ["collector.num_workers=2", "train.num_envs=2"] if collector == "multisync" else ["train.num_envs=1"]
    args = [*DOOM, f"collector={collector}", *envs]
    command = [sys.executable, str(ROOT / "recipes" / "train.py"), *args, f"hydra.run.dir={tmp_path}"]
    run = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        wait_for(lambda: (tmp_path / "checkpoint.pt").exists() or run.poll() is not None, 240, "the first checkpoint")
        assert run.poll() is None, run.communicate()[1][-3000:]
        engines = wait_for(lambda: [p for p in descendants(run.pid) if command_name(p) == "vizdoom"], 30, "the engines")
        for pid in engines:
            os.kill(pid, signal.SIGKILL)
        killed = time.monotonic()
        _, stderr = run.communicate(timeout=STOP_WITHIN_S)
        stopped_after = time.monotonic() - killed
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert run.returncode != 0 and not (tmp_path / "results.json").exists()
    assert stopped_after < STOP_WITHIN_S
    assert "DoomTwoRoutesEnv" in stderr and "resume=true" in stderr, stderr[-3000:]
    iteration = load_checkpoint(tmp_path / "checkpoint.pt")["iteration"]
    assert 1 <= iteration < 6 // (2 if collector == "multisync" else 1)
    if collector == "multisync":
        return  # resuming is the same code path as for sync, tested there; worker processes cost a minute to start
    train(config(*args, "resume=true"), tmp_path)  # what the recipe runs with resume=true, in this process
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["train_episodes"] == 6 and results["history"][0]["iteration"] == 1


def test_disconnected_pybullet_client_stops_the_run_naming_the_env_and_resume_finishes(tmp_path):
    args = [
        "env=grasp",
        "algo=ql_lp",
        "train.episodes=6",
        "train.num_envs=1",
        "eval.every=1000",
        "eval.episodes=1",
        "eval.num_envs=1",
        "eval.final_episodes=2",
        "eval.final_num_envs=1",
        "checkpoint.every=1",
        "progress=false",
        "plots=false",
    ]
    connected_before = {client for client in range(64) if pybullet.isConnected(physicsClientId=client)}

    def disconnect_this_runs_clients():  # the training env's and the evaluation env's
        clients = [c for c in range(64) if c not in connected_before and pybullet.isConnected(physicsClientId=c)]
        for client in clients:
            pybullet.disconnect(physicsClientId=client)
        return bool(clients)

    message, stopped_after = train_and_sabotage_after_the_first_checkpoint(
        config(*args), tmp_path, disconnect_this_runs_clients
    )
    assert stopped_after < STOP_WITHIN_S
    assert "grasp" in message and "resume=true" in message, message
    iteration = load_checkpoint(tmp_path / "checkpoint.pt")["iteration"]
    assert 1 <= iteration < 6 and not (tmp_path / "results.json").exists()
    resumed = train(config(*args, "resume=true"), tmp_path)
    assert resumed["train_episodes"] == 6 and len(resumed["history"]) == 6

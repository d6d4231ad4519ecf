"""``reproduce.py`` beyond this machine: every run of a sweep as a task on a real Ray cluster (a head and a worker
node, started here on loopback addresses only), with the local launcher's skip / resume / publish behaviour; a Ray
address that does not answer; the SLURM launcher's dry run."""

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from conftest import run_script_in_process, without_wall_time

from torchrl_lp.recipes.reproduce import ray_address_answers

ROOT = Path(__file__).resolve().parents[1]
REPRODUCE = ROOT / "recipes" / "reproduce.py"
TINY = ["train.episodes=16", "train.num_envs=4", "eval.final_episodes=20", "eval.final_num_envs=10", "plots=false"]
RAY = Path(sys.executable).with_name("ray")
# 127.0.0.2 and .3, not 127.0.0.1: Ray replaces "127.0.0.1" and "localhost" by the machine's outward address
HEAD, WORKER = "127.0.0.2", "127.0.0.3"
NODES_UP = """
import sys, time, ray
ray.init(address=sys.argv[1])
deadline = time.monotonic() + 120
while sum(node["Alive"] for node in ray.nodes()) < 2 and time.monotonic() < deadline:
    time.sleep(1)
print(sum(node["Alive"] for node in ray.nodes()))
"""


def stop(process: subprocess.Popen) -> None:
    """Ends a ``ray start --block`` and every process it started (its own process group), SIGKILL after 20 s."""
    for sent in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(process.pid, sent)
        except ProcessLookupError:
            return
        try:
            process.wait(timeout=20)
            return
        except subprocess.TimeoutExpired:
            continue


@pytest.fixture(scope="module")
def ray_cluster():
    """The address of a Ray cluster of two nodes with one CPU each, a head and a worker, on loopback addresses."""
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths must fit in 107 bytes
    with socket.socket() as probe:
        probe.bind((HEAD, 0))
        port = probe.getsockname()[1]
    address = f"{HEAD}:{port}"
    common = ["--block", "--num-cpus=1", f"--temp-dir={temp}", "--disable-usage-stats"]
    started = []
    try:
        for args in (
            ["--head", f"--node-ip-address={HEAD}", f"--port={port}", "--include-dashboard=false"],
            [f"--address={address}", f"--node-ip-address={WORKER}"],
        ):
            with open(Path(temp) / f"start{len(started)}.log", "w") as log:  # the process keeps its own handle
                command = [str(RAY), "start", *args, *common]
                started.append(subprocess.Popen(command, stdout=log, stderr=log, start_new_session=True))
            deadline = time.monotonic() + 60
            while ray_address_answers(address) is not None and time.monotonic() < deadline:
                time.sleep(1)
        up = subprocess.run([sys.executable, "-c", NODES_UP, address], capture_output=True, text=True, timeout=180)
        assert up.stdout.strip().endswith("2"), up.stderr[-2000:]
        yield address
    finally:
        for process in reversed(started):
            stop(process)
        shutil.rmtree(temp, ignore_errors=True)


def reproduce(*args, cwd):
    """``recipes/reproduce.py *args`` as a user runs it (Ray's driver stays out of the test process)."""
    result = subprocess.run([sys.executable, str(REPRODUCE), *args], cwd=cwd, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


@pytest.mark.ray
@pytest.mark.slow
def test_a_sweep_runs_as_tasks_on_both_nodes_of_a_ray_cluster_and_resumes_and_skips_as_the_local_one(
    ray_cluster, tmp_path
):
    out, docs = tmp_path / "runs", tmp_path / "docs"
    sweep = ["--envs", "cliff", "--rows", "ql_lp_gamma1.0", "--seeds", "2", "--launcher", "ray"]
    sweep += ["--ray-address", ray_cluster, "--out", str(out), "--docs", str(docs), *TINY]
    first = reproduce(*sweep, cwd=tmp_path)
    assert "0 to resume, 0 to restart (killed before a checkpoint), 2 new" in first
    ran_on = dict(re.findall(r"cliff/ql_lp_gamma1\.0/(seed\d): finished on node (\S+)", first))
    assert sorted(ran_on) == ["seed0", "seed1"] and set(ran_on.values()) == {HEAD, WORKER}, "one run on each node"
    published = sorted(p.relative_to(docs / "runs").as_posix() for p in docs.glob("runs/cliff/*/seed*.json"))
    assert published == ["cliff/ql_lp_gamma1.0/seed0.json", "cliff/ql_lp_gamma1.0/seed1.json"]
    assert "report: " in first and (docs / "results.md").is_file()

    # An interrupted run (results.json gone, its checkpoint kept) is resumed on the cluster, and ends as it did.
    seed1 = out / "cliff" / "ql_lp_gamma1.0" / "seed1"
    reference = json.loads((seed1 / "results.json").read_text())
    (seed1 / "results.json").unlink()
    second = reproduce(*sweep, cwd=tmp_path)
    assert "1 finished, 0 published (no run directory), 1 to resume, 0 to restart" in second
    assert "resume=true" in second and "seed1: finished on node" in second and "seed0: finished" not in second
    resumed = json.loads((seed1 / "results.json").read_text())
    assert without_wall_time(resumed["history"]) == without_wall_time(reference["history"])

    # A fresh clone has the published runs alone: nothing is submitted.
    shutil.rmtree(out)
    third = reproduce(*sweep, cwd=tmp_path)
    assert "0 finished, 2 published (no run directory), 0 to resume, 0 to restart" in third and "$ " not in third


def test_an_address_where_no_ray_answers_is_named_within_30_s_and_no_run_starts(tmp_path):
    with socket.socket() as silent:  # takes connections (the kernel's backlog), never says a word
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        address = f"127.0.0.1:{silent.getsockname()[1]}"
        started = time.monotonic()
        result = run_script_in_process(
            REPRODUCE,
            *("--envs", "cliff", "--rows", "ql_lp_gamma1.0", "--seeds", "1", "--launcher", "ray"),
            *("--ray-address", address, "--out", str(tmp_path / "runs"), *TINY),
            cwd=tmp_path,
        )
        elapsed = time.monotonic() - started
    assert result.returncode != 0 and elapsed < 30, (result.returncode, elapsed)
    assert f"--ray-address {address}: no Ray cluster answers there (timed out); no run was started" in result.stderr
    assert not (tmp_path / "runs").exists() and "$ " not in result.stdout
    with pytest.raises(SystemExit, match=r"--ray-address must be host:port \(or ray://host:port\), got 'nowhere'"):
        ray_address_answers("nowhere")


def test_dry_runs_print_the_slurm_jobs_and_the_ray_tasks_they_would_start_and_start_none(tmp_path):
    out = tmp_path / "runs"
    sweep = ["--envs", "cliff", "--rows", "ql_lp_gamma1.0", "--seeds", "2", "--out", str(out), "--dry-run"]
    slurm = ["hydra.launcher.partition=cpu", "hydra.launcher.timeout_min=120", "hydra.launcher.mem_gb=4"]
    result = run_script_in_process(REPRODUCE, *sweep, "--launcher", "submitit_slurm", *slurm, *TINY, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    settings = result.stdout.split("each job submitted with:\n", 1)[1]
    for line in ("partition: cpu", "timeout_min: 120", "mem_gb: 4", "cpus_per_task: null", "array_parallelism: 256"):
        assert f"\n{line}\n" in f"\n{settings}", line
    (command,) = [line for line in result.stdout.splitlines() if line.startswith("$ ")]
    assert command.startswith("$ -m torchrl_lp.recipes.train -m hydra/launcher=submitit_slurm env=cliff algo=ql_lp")
    assert "hydra.launcher.partition=cpu" in command and command.endswith("seed=0,1 hydra.sweep.subdir=seed${seed}")
    assert "dry run: nothing was started, published or reported" in result.stdout and not out.exists()

    on_ray = run_script_in_process(REPRODUCE, *sweep, "--launcher", "ray", "--ray-address", "nowhere:1", *TINY)
    assert on_ray.returncode == 0, on_ray.stderr[-3000:]
    commands = [line for line in on_ray.stdout.splitlines() if line.startswith("$ ")]
    assert [c.split("seed=")[-1] for c in commands] == [
        "0 hydra.sweep.subdir=seed${seed}",
        "1 hydra.sweep.subdir=seed${seed}",
    ]
    assert all("-m hydra/launcher=basic " in c for c in commands) and not out.exists()

    unknown = run_script_in_process(REPRODUCE, *sweep, "--launcher", "nosuch", cwd=tmp_path)
    assert unknown.returncode != 0 and "--launcher nosuch: hydra cannot set up that launcher" in unknown.stderr

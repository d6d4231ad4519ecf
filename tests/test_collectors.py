"""The training loop's collectors with worker processes: TorchRL's ``MultiSyncCollector`` and its ``RayCollector`` on a
local Ray instance (2 workers each), on the real cliff and ViZDoom envs (PyBullet in workers: tests/test_grasp_env.py).
Every batch must hold one whole episode per env, so that the loop masks stay exact; a worker killed mid-run stops the
run with a clear error."""

import json
import os
import re
import signal
import subprocess
import sys

import pytest
import torch
from conftest import CONFIG_DIR, without_wall_time
from conftest import compose_config as config
from test_engine_faults import STOP_WITHIN_S, train_and_sabotage_after_the_first_checkpoint

from torchrl_lp.training import load_checkpoint, train
from torchrl_lp.training.collectors import check_collector, make_collector
from torchrl_lp.training.loop import STARTING_WORKER_ERR, build_task
from torchrl_lp.transforms import LoopMaskTransform

SMALL = [
    "train.episodes=40",
    "train.num_envs=4",
    "eval.every=5",
    "eval.final_episodes=20",
    "eval.final_num_envs=10",
    "progress=false",
    "plots=false",
    "collector.num_workers=2",
]


@pytest.fixture(scope="module")
def ray_runtime():
    """One local Ray instance for the training runs through Ray (starting one takes seconds): a RayCollector finds it
    running and leaves it up at its shutdown."""
    import ray

    ray.init(num_cpus=os.cpu_count(), include_dashboard=False)
    yield
    ray.shutdown()


class RecordingCollector:
    """A collector that keeps a copy of every batch it yields (before the loop masks it) with the frames it stepped."""

    def __init__(self, collector):
        self.collector, self.batches = collector, []

    def __getattr__(self, name):
        return getattr(self.collector, name)

    def __iter__(self):
        for batch in self.collector:
            self.batches.append((self.collector.frames_stepped, batch.clone()))
            yield batch


@pytest.fixture
def built_collectors(monkeypatch):
    """Every collector the training loop builds, as a :class:`RecordingCollector`."""
    from torchrl_lp.training import loop

    built, real_make_collector = [], loop.make_collector

    def make_collector(*args, **kwargs):
        built.append(RecordingCollector(real_make_collector(*args, **kwargs)))
        return built[-1]

    monkeypatch.setattr(loop, "make_collector", make_collector)
    return built


# Worker processes with a Q-table (QL-LP), Ray actors with networks (PPO-LP): each a whole run and a rerun of it. The
# first run through Ray starts and stops its own local instance, as a user's run does; the rerun shares the module's.
# (The engines in workers: doom through MultiSyncCollector below; Ray starts cost seconds, so no engine run goes through
# Ray.)
@pytest.mark.parametrize("name, algo", [("multisync", "ql_lp"), ("ray", "ppo_lp")])
def test_lp_trains_through_worker_collectors_on_whole_episodes_with_exact_masks(
    name, algo, tmp_path, request, brute_force, built_collectors
):
    overrides = ["env=cliff", f"algo={algo}", f"collector={name}", *SMALL]
    results = train(config(*overrides), tmp_path / "a")
    saved = json.loads((tmp_path / "a" / "results.json").read_text())
    assert saved["train_episodes"] == 40 and len(saved["history"]) == 10 and saved["eval_episodes"] == 20
    assert 40 <= saved["train_frames"] == saved["history"][-1]["frames"] <= 40 * 30
    assert saved["ci_low"] <= saved["success_rate"] <= saved["ci_high"]
    assert all(0.0 <= row["loop_rate"] <= 1.0 for row in saved["history"])
    learnt = (
        torch.tensor(saved["q_table"]).abs().sum() > 0
        if algo == "ql_lp"
        else any(row["loss"] != 0 for row in saved["history"])
    )
    assert learnt, "the workers' episodes reached the learner"
    # Every batch the workers gave the loop: one whole episode per env, trajectory ids unique across workers and
    # batches, and the loop mask of each equal to the brute-force one.
    (collector,) = built_collectors
    task = build_task(config("env=cliff"))
    transform, seen_ids = LoopMaskTransform(task.metric), set()
    assert len(collector.batches) == 10
    for frames_stepped, batch in collector.batches:
        assert frames_stepped == 2 * 2 * task.max_steps, "one row of max_steps frames per env, workers stacked"
        episodes = transform(batch)
        done = episodes["next", "done"].reshape(-1)
        assert int(done.sum()) == 4, "exactly one finished episode per env"
        ids = episodes["collector", "traj_ids"]
        assert len(torch.unique_consecutive(ids)) == 4 and not seen_ids & set(ids.tolist()), (
            "ids unique across workers and batches"
        )
        seen_ids |= set(ids.tolist())
        assert episodes["loop_mask"].reshape(-1).tolist() == brute_force(
            episodes["observation"].tolist(), done.tolist()
        )
    # Weights reach the workers after every update: the greedy evaluations use the same policy the workers act with, and
    # a rerun with the same seed (worker RNGs seeded from it) collects the same episodes and learns the same values.
    if name == "ray":
        request.getfixturevalue("ray_runtime")
    again = train(config(*overrides), tmp_path / "b")
    assert without_wall_time(again["history"]) == without_wall_time(results["history"])
    assert again["success_rate"] == results["success_rate"]
    if algo == "ql_lp":  # PPO's networks are not in results.json: its losses in the history stand for them
        assert again["q_table"] == results["q_table"]


def worker_pid(collector, name: str) -> int:
    """The pid of the last worker process of a multisync collector, or of the last actor of a Ray collector."""
    if name == "multisync":
        return collector.procs[-1].pid
    import ray

    return ray.get(collector.remote_collectors[-1].__ray_call__.remote(lambda actor: os.getpid()))


# A worker process that dies mid-run (SIGKILL, as the OOM killer sends) stops the run within seconds with the error of
# any other failure: it names the env and says how to resume, and the last checkpoint loads (resuming is the path
# tested in test_engine_faults.py). Never a hang.
# Ray reports it where the run meets the dead actor first: a batch it waits for (Ray's ActorDiedError) or a weight
# update (TorchRL's weight sync over torch.distributed's gloo).
@pytest.mark.parametrize(
    "name, names_the_worker",
    [("multisync", r"worker 1 \(exit code -9\)"), ("ray", r"The actor died|caused by a remote worker crashing")],
)
def test_a_killed_worker_stops_the_run_naming_the_env_and_its_checkpoint_loads(
    name, names_the_worker, tmp_path, request, built_collectors
):
    if name == "ray":
        request.getfixturevalue("ray_runtime")  # the actors start in seconds; the own-start path is tested above

    def kill_a_worker():
        os.kill(worker_pid(built_collectors[0].collector.collector, name), signal.SIGKILL)  # past FirstEpisodes
        return True

    # a run this long (500 iterations) would outlast the kill by far
    cfg = config("env=cliff", "algo=ql_lp", f"collector={name}", *SMALL, "train.episodes=2000", "checkpoint.every=1")
    message, stopped_after = train_and_sabotage_after_the_first_checkpoint(cfg, tmp_path, kill_a_worker)
    assert stopped_after < STOP_WITHIN_S
    assert re.search(names_the_worker, message) and "env=cliff" in message and "resume=true" in message, message
    assert load_checkpoint(tmp_path / "checkpoint.pt")["iteration"] >= 1 and not (tmp_path / "results.json").exists()


# A user's script that calls train() with worker processes, not under `if __name__ == "__main__":`. Each worker
# ('spawn', a user's default) imports it and so calls train() again.
UNGUARDED_SCRIPT = """
import sys
from hydra import compose, initialize_config_dir
from torchrl_lp.training import train
with initialize_config_dir(config_dir=sys.argv[1], version_base="1.3"):
    cfg = compose("config", overrides=["env=cliff", "collector=multisync", "collector.num_workers=2",
                                       "train.num_envs=2", "train.episodes=4", "progress=false", "plots=false"])
train(cfg, sys.argv[2])
"""


def test_an_unguarded_script_with_workers_fails_saying_what_to_do_instead_of_hanging(tmp_path):
    script = tmp_path / "unguarded.py"
    script.write_text(UNGUARDED_SCRIPT)
    try:  # before the fix, the workers and then the script itself hung at their exits
        run = subprocess.run(
            [sys.executable, str(script), CONFIG_DIR, str(tmp_path / "run")],
            capture_output=True,
            text=True,
            cwd=tmp_path,
            timeout=180,
        )
    except subprocess.TimeoutExpired as hang:
        raise AssertionError(
            f"the script still ran after 180 s: {hang.stderr[-3000:] if hang.stderr else ''}"
        ) from None
    assert run.returncode != 0 and not (tmp_path / "run" / "results.json").exists()
    assert STARTING_WORKER_ERR in run.stderr, run.stderr[-3000:]  # each worker's own error says what to change
    assert "Training env=cliff (ql_lp, seed 0) stopped in" in run.stderr, run.stderr[-3000:]  # and the script's


def test_mc_lp_trains_on_doom_through_multisync(tmp_path):
    overrides = [
        "env=doom",
        "algo=mc_lp",
        "collector=multisync",
        "collector.num_workers=2",
        "env.kwargs.max_steps=40",
        "train.episodes=4",
        "train.num_envs=2",
        "eval.every=2",
        "eval.episodes=1",
        "eval.num_envs=1",
        "eval.final_episodes=2",
        "eval.final_num_envs=2",
        "progress=false",
    ]
    saved = train(config(*overrides), tmp_path)
    assert saved["train_episodes"] == 4 and len(saved["history"]) == 2 and 4 <= saved["train_frames"] <= 4 * 40
    assert all(0.0 <= row["loop_rate"] <= 1.0 for row in saved["history"]) and saved["eval_episodes"] == 2


@pytest.mark.parametrize(
    "name, num_envs, num_workers, message",
    [
        ("bogus", 4, 2, r"Unknown collector 'bogus'; choose one of \['sync', 'multisync', 'ray'\]"),
        ("multisync", 3, 2, r"train.num_envs=3 must be a multiple of collector.num_workers=2"),
        ("ray", 4, 0, r"collector.num_workers must be a positive integer, got 0"),
    ],
)
def test_bad_collector_settings_name_the_value(name, num_envs, num_workers, message):
    with pytest.raises(ValueError, match=message):
        check_collector(name, num_envs=num_envs, num_workers=num_workers)


def test_uneven_split_fails_before_anything_starts(tmp_path):
    with pytest.raises(ValueError, match=r"train.num_envs=3 must be a multiple of collector.num_workers=2"):
        train(config("env=cliff", "collector=multisync", *SMALL, "train.num_envs=3"), tmp_path)
    assert not (tmp_path / "checkpoint.pt").exists()


def test_ray_collector_without_ray_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` raise ImportError, as on a machine without it
    task = build_task(config("env=cliff"))
    with pytest.raises(ImportError, match=r"pip install 'torchrl-lp\[ray\]'"):
        make_collector("ray", task.make_env, None, num_envs=2, max_steps=30, seed=0, total_frames=60, num_workers=2)

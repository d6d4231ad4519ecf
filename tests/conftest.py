"""Shared test helpers: the brute-force reference of the loop mask (a literal transcription of Algorithm 1)."""

import contextlib
import dataclasses
import io
import multiprocessing
import os
import runpy
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
warnings.filterwarnings("ignore", category=DeprecationWarning, module="torchrl")

import pytest  # noqa: E402
import torch  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402

from torchrl_lp.recipes import CONFIG_DIR as RECIPES_CONFIG_DIR  # noqa: E402

torch.set_num_threads(1)

# Worker processes that the tests start in this process (MultiSyncCollector, ParallelEnv without an explicit start
# method) come from a forkserver that has imported torch, TorchRL and this package once. Each starts as TorchRL's
# default "spawn" starts it (pickled, inheriting nothing of the test process) but without importing torch again, which
# costs seconds per worker. The runs of recipes/train.py in a subprocess keep the default spawn, as a user's run does.
multiprocessing.set_forkserver_preload(["torch", "tensordict", "torchrl.envs", "torchrl.collectors", "torchrl_lp"])
multiprocessing.set_start_method("forkserver", force=True)  # force: even where torchrl, imported first, chose spawn

CONFIG_DIR = str(RECIPES_CONFIG_DIR)
TRAIN_SCRIPT = Path(__file__).resolve().parents[1] / "recipes" / "train.py"


def compose_config(*overrides):
    """recipes/train.py's config with ``overrides``, composed as the recipe does."""
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


def brute_force_loop_mask(states, done, same=lambda a, b: a == b):
    """Algorithm 1's inner loops: phi_t = AND over i < t < j of the same episode of (s_i != s_j).

    ``states`` is a sequence of per-step states of one row, ``done`` a sequence of bools; returns a list of bools.
    """
    episode, current = [], 0
    for t in range(len(states)):
        episode.append(current)
        if done[t]:
            current += 1
    phi = []
    for t in range(len(states)):
        keep = True
        for i in range(t):
            for j in range(t + 1, len(states)):
                if episode[i] == episode[t] == episode[j] and same(states[i], states[j]):
                    keep = False
        phi.append(keep)
    return phi


def without_wall_time(history):
    """A run's history without its wall-clock column: what two runs of one seed must share exactly."""
    return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in history]


def kill_after_first_checkpoint(args, run_dir: Path, *, timeout_s: float = 120.0) -> None:
    """Starts ``recipes/train.py *args hydra.run.dir=run_dir`` in a subprocess and SIGKILLs it once its first
    checkpoint is written; fails unless it died mid-run (a checkpoint, no results.json).

    The run is a session of its own, killed whole: the run and its engine processes die together, as on a killed
    machine (killing the run alone would leave its ViZDoom engines orphaned after the test)."""
    command = [sys.executable, str(TRAIN_SCRIPT), *args, f"hydra.run.dir={run_dir}"]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + timeout_s
    while not (run_dir / "checkpoint.pt").exists() and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.02)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    assert (run_dir / "checkpoint.pt").exists() and not (run_dir / "results.json").exists(), (
        "the run was not killed mid-way"
    )


def run_script_in_process(script, *args, cwd=None) -> subprocess.CompletedProcess:
    """``python script *args`` run in this process: its exit status and what it printed, as ``subprocess.run`` gives
    them, without the seconds a subprocess spends importing torch again: for the scripts other than
    ``recipes/train.py``, its paths that stop before training (``--help``, config errors, a refused run) and a test's
    later runs; a test's first training run goes through a subprocess, as a user starts it. The script's
    ``torch.set_num_threads`` is undone afterwards."""
    stdout, stderr, returncode = io.StringIO(), io.StringIO(), 0
    argv, path, cwd_before, threads = sys.argv, sys.path, os.getcwd(), torch.get_num_threads()
    sys.argv, sys.path = [str(script), *args], [str(Path(script).parent), *sys.path]  # as `python script` sets them
    try:
        os.chdir(cwd or cwd_before)
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            runpy.run_path(str(script), run_name="__main__")
    except SystemExit as exit_:  # what the interpreter does with it
        if isinstance(exit_.code, str):
            stderr.write(exit_.code + "\n")
        returncode = 1 if isinstance(exit_.code, str) else exit_.code or 0
    finally:
        sys.argv, sys.path = argv, path
        os.chdir(cwd_before)
        torch.set_num_threads(threads)
    return subprocess.CompletedProcess(
        [sys.executable, str(script), *args], returncode, stdout.getvalue(), stderr.getvalue()
    )


@pytest.fixture
def brute_force():
    return brute_force_loop_mask


@pytest.fixture
def built_env_sizes(monkeypatch):
    """The ``(role, num_envs)`` of every env that :func:`~torchrl_lp.training.train` builds, in order: ``train`` for the
    training env, ``eval`` for the evaluation and the final evaluation. The envs themselves are built as asked (real
    engines); only the request is recorded."""
    from torchrl_lp.training import loop

    sizes, real_build_task = [], loop.build_task

    def recording(role, make):
        def make_env(num_envs, seed):
            sizes.append((role, num_envs))
            return make(num_envs, seed)

        return make_env

    def build_task(cfg):
        task = real_build_task(cfg)
        return dataclasses.replace(
            task,
            make_env=recording("train", task.make_env),
            make_eval_env=recording("eval", task.make_eval_env or task.make_env),
        )

    monkeypatch.setattr(loop, "build_task", build_task)
    return sizes


def loss_batch_sizes(learner, episodes) -> list[int]:
    """The batch size of every loss call (one per SGD step) of ``learner.update(episodes)``."""
    sizes = []
    hook = learner.loss.register_forward_pre_hook(lambda module, args: sizes.append(args[0].batch_size.numel()))
    try:
        learner.update(episodes)
    finally:
        hook.remove()
    return sizes


def random_episodes(task, env, *, count: int, seed: int) -> list:
    """``count`` whole episodes of a uniformly random policy on ``env`` (seeded), each with its loop mask. The
    collector is not shut down: that would close ``env``, which the caller owns."""
    from torchrl.envs.utils import RandomPolicy

    from torchrl_lp.training.collectors import EpisodeCollector
    from torchrl_lp.transforms import LoopMaskTransform

    torch.manual_seed(seed)
    env.set_seed(seed)
    collector = EpisodeCollector(env, RandomPolicy(env.action_spec), max_steps=task.max_steps)
    loop_mask = LoopMaskTransform(task.metric)
    return [loop_mask(collector.collect()) for _ in range(count)]


def check_pixel_learner(
    learner, env, episode, *, privileged_key: str, minibatch_size: int, epochs: int, loop_penalty: bool
):
    """What an engine env's env_algo settings must make of a learner built on ``env`` (one slot):

    - its policies read the camera frame alone (``step_count``: epsilon per episode), and the greedy one gives one
      output per action of the env whatever ``privileged_key`` holds;
    - one update over copies of ``episode`` (whole, with its loop mask), more than one minibatch in all, runs
      ``epochs`` passes of minibatches of ``minibatch_size`` (the generic rules step once per episode, or once per epoch
      on PPO's 256);
    - an LP learner refuses a batch without the loop mask; a baseline never reads it.
    """
    for policy in (learner.policy, learner.greedy):
        assert "pixels" in policy.in_keys and set(policy.in_keys) <= {"pixels", "step_count"}, policy.in_keys
    td = env.reset()
    moved = td.clone().set(privileged_key, td[privileged_key] + 1.0)
    output = "action_value" if "action_value" in learner.greedy.out_keys else "logits"  # a Q-network, or PPO's actor
    with torch.no_grad():
        values = learner.greedy(td.clone())[output]
        assert values.shape == (1, env.action_spec.space.n) and torch.equal(values, learner.greedy(moved)[output])
    episodes = torch.cat([episode] * (minibatch_size // episode.numel() + 1))
    n = episodes.numel()
    if output == "logits":  # what PPO's exploring policy writes while collecting: the log-probability of its action
        with torch.no_grad():
            log_prob = learner.greedy.get_dist(episodes.clone()).log_prob(episodes["action"])
        episodes[learner.loss.tensor_keys.sample_log_prob] = log_prob
    if loop_penalty:
        with pytest.raises(KeyError, match="loop_penalty=True needs the loop-mask key 'loop_mask'"):
            learner.update(episodes.exclude("loop_mask"))
    else:
        episodes = episodes.exclude("loop_mask")
    passes = [minibatch_size] * (n // minibatch_size) + [n % minibatch_size] * (n % minibatch_size > 0)
    assert loss_batch_sizes(learner, episodes) == epochs * passes


# Markers for subsets (registered in pyproject.toml): by file or name for the engines; for Ray, the tests that start
# a Ray collector (collector name "ray" as a parameter).
ENGINE_TEST_FILES = {
    "test_batched_engines.py",
    "test_doom_env.py",
    "test_doom_training.py",
    "test_engine_faults.py",
    "test_grasp_env.py",
    "test_grasp_training.py",
}


# The files whose tests take longest (worker processes, Ray, engines, recipe subprocesses), longest first. Under xdist
# (`make test` hands tests out one at a time to its 2 workers) the tests go out in this order, so that the long ones
# start first and the many short ones fill in at the end, instead of one worker finishing a long test alone. Measured
# with `pytest --durations=0`; files not named here follow in their usual order.
LONGEST_FIRST = [
    "test_collectors.py",
    "test_reproduce.py",
    "test_episode_collection.py",
    "test_grasp_resume.py",
    "test_recipes.py",
    "test_engine_faults.py",
    "test_grasp_env.py",
    "test_training.py",
    "test_grasp_training.py",
    "test_docs.py",
    "test_frozenlake.py",
    "test_batched_engines.py",
    "test_docstrings.py",
    "test_trainers.py",
    "test_variants.py",
    "test_doom_env.py",
    "test_checkpoint.py",
    "test_readme.py",
    "test_packaging.py",
    "test_doom_training.py",
]


def pytest_collection_modifyitems(config, items):
    if hasattr(config, "workerinput"):  # an xdist worker; a plain run keeps pytest's order
        rank = {name: position for position, name in enumerate(LONGEST_FIRST)}
        items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: each file's tests keep their order
    for item in items:
        if item.path.name in ENGINE_TEST_FILES or "doom" in item.name or "grasp" in item.name:
            item.add_marker(pytest.mark.engine)
        params = getattr(getattr(item, "callspec", None), "params", {})
        if params.get("name") == "ray" and "message" not in params:
            item.add_marker(pytest.mark.ray)

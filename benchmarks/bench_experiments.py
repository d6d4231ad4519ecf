"""Experiments at paper scale (issue 11): batched engines against their baselines, measured in one run.

Parts (each prints its figures, the ratios against its baseline, and the load average):

1. **Doom collection**, uniformly random actions, ``N`` engines: the training path (``BatchedDoomEnv`` + ``StepCounter``
   through a TorchRL ``Collector``, slots stepped in ``min(N, cores)`` threads, and with ``threads=1``) against a raw
   ViZDoom loop over the **same N engines** (``make_action`` + ``get_state`` + ``new_episode`` at the episode's end,
   one engine after the other, no Python bookkeeping; target: batched >= 70 % of raw),
   against today's path (``GymEnv``, or a ``ParallelEnv`` of ``N`` worker processes) and, where ``envpool`` is
   installed, against EnvPool's stock ViZDoom (``MyWayHome-v1``, 64x64 RGB, frame skip 4, 2 threads) as a speed
   reference. EnvPool is timed through its own gymnasium API: TorchRL 0.14.1's ``MultiThreadedEnv`` converts specs with
   the legacy ``gym`` package, which this project does not install. EnvPool cannot host the project's task (a map
   generated at run time, the privileged position, the random initial health, success decided by position in Python).
2. **Grasp collection** (64x64 pixels, random starts, as in training): ``BatchedGraspEnv`` (slots one after the other,
   the default, and in 2 threads) against the per-env path (one ``GymEnv``; a ``ParallelEnv`` of ``N`` workers). On a
   loaded machine more processes get a larger share of the cores, which favours the ``ParallelEnv``.
3. **Batched evaluation**: greedy episodes of an untrained doom MC network, ``evaluate_success`` over 1 slot against
   ``N`` slots (frames/s).
4. ``--e2e``: a default doom MC-LP run and a default grasp PPO-LP run end to end through ``recipes/train.py`` (training
   + the final 1000-episode evaluation), timed as subprocesses (targets: <= 4 min and <= 6 min, alone on the machine).

Run it alone on a quiet machine: ``python benchmarks/bench_experiments.py`` (add ``--e2e`` for part 4). ``--quick`` is a
smoke run (2 engines, few steps, a tiny ``--e2e``): its figures mean nothing.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torchrl.collectors import Collector
from torchrl.envs import StepCounter, TransformedEnv

from torchrl_lp.envs.doom import ACTIONS, BatchedDoomEnv, make_doom_env
from torchrl_lp.envs.grasp import BatchedGraspEnv, make_grasp_env
from torchrl_lp.evaluation import evaluate_success
from torchrl_lp.training.tasks import doom_task, grasp_task
from torchrl_lp.transforms import GridCell

ROOT = Path(__file__).resolve().parents[1]
DOOM_MAX_STEPS = 262  # recipes/conf/env/doom.yaml
GRASP_KWARGS = {"obs_mode": "pixels", "width": 64, "height": 64, "start": "random"}  # recipes/conf/env/grasp.yaml
E2E_TARGETS = {"doom mc_lp": 240.0, "grasp ppo_lp": 360.0}


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.2f} (5 min {five:.2f}) on {os.cpu_count()} cores"


@contextlib.contextmanager
def kept_torch_threads():
    """Restores this process's torch thread count: starting a ``ParallelEnv`` changes it (1 -> 2 here), and two
    intra-op threads on loaded cores made a later conv-net evaluation ~30x slower (measured)."""
    threads = torch.get_num_threads()
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def collector_rate(env, frames_per_batch: int, batches: int) -> float:
    """Agent steps/s of a ``Collector`` with TorchRL's random policy, timed after its first batch (start-up, resets)."""
    # total_frames=-1: a collector that reaches its total shuts down and closes the env, which is measured again.
    collector = Collector(env, None, frames_per_batch=frames_per_batch, total_frames=-1)
    try:
        iterator = iter(collector)
        next(iterator)
        start = time.perf_counter()
        frames = sum(next(iterator).numel() for _ in range(batches))
        return frames / (time.perf_counter() - start)
    finally:
        collector.shutdown(close_env=False)  # the env is measured again, then closed by its owner


def raw_doom_rate(engines, steps: int, rng: np.random.Generator) -> float:
    """The same engines driven directly: what the batched env's Python, tensors and Collector add to is this."""
    buttons = [list(b) for _, b in ACTIONS]
    games = [(engine.game, engine.scenario.geometry.goal, engine.frame_skip) for engine in engines]
    for game, _, _ in games:
        game.new_episode()
    start = time.perf_counter()
    for _ in range(steps):
        for game, goal, frame_skip in games:
            game.make_action(buttons[rng.integers(len(buttons))], frame_skip)
            state = None if game.is_episode_finished() else game.get_state()
            if state is None or goal.contains(*state.game_variables[:2]):
                game.new_episode()
    return steps * len(games) / (time.perf_counter() - start)


def envpool_rate(num_envs: int, steps: int, rng: np.random.Generator) -> float | None:
    try:
        import envpool
    except ImportError:
        return None
    env = envpool.make(
        "MyWayHome-v1",
        env_type="gymnasium",
        num_envs=num_envs,
        img_height=64,
        img_width=64,
        frame_skip=4,
        stack_num=1,
        use_combined_action=True,
        num_threads=min(num_envs, os.cpu_count() or 1),
        seed=0,
    )
    try:
        env.reset()
        actions = env.action_space.n
        for _ in range(10):
            env.step(rng.integers(actions, size=num_envs))
        start = time.perf_counter()
        for _ in range(steps):
            env.step(rng.integers(actions, size=num_envs))  # EnvPool auto-resets finished envs
        return steps * num_envs / (time.perf_counter() - start)
    finally:
        env.close()


def rounds_best(measure, rounds: int) -> float:
    """The best of ``rounds`` measurements: the least disturbed by other jobs on shared cores."""
    return max(measure() for _ in range(rounds))


def report(title: str, rates: dict[str, float | None], baseline: str, targets: dict[str, float] | None = None) -> None:
    print(f"\n{title}  [{load()}]")
    base = rates[baseline]
    for name, rate in rates.items():
        if rate is None:
            print(f"  {name:46} not measured (envpool not installed: pip install envpool)")
            continue
        target = (targets or {}).get(name)
        goal = f"  (target >= {target:.0%})" if target is not None else ""
        print(f"  {name:46} {rate:9.0f} agent steps/s  {rate / base:6.1%} of {baseline}{goal}")


def doom_collection(num_envs: int, steps: int, rounds: int, seed: int) -> None:
    task = doom_task(metric=GridCell(key="position", cell_size=32.0), max_steps=DOOM_MAX_STEPS)
    batched = task.make_env(num_envs, seed)
    rng = np.random.default_rng(seed)
    # The same engine processes, stepped one slot after the other (threads=1) instead of in the default threads.
    sequential = TransformedEnv(
        BatchedDoomEnv(num_envs=num_envs, seed=seed, max_steps=DOOM_MAX_STEPS, threads=1), StepCounter()
    )
    try:
        raw = rounds_best(lambda: raw_doom_rate(batched.base_env.engines, steps, rng), rounds)
        ours = rounds_best(lambda: collector_rate(batched, num_envs * steps, 1), rounds)
        one_thread = rounds_best(lambda: collector_rate(sequential, num_envs * steps, 1), rounds)
    finally:
        batched.close()
        sequential.close()
    with kept_torch_threads():
        today = TransformedEnv(
            make_doom_env(num_workers=num_envs, seed=seed, categorical_action_encoding=True, max_steps=DOOM_MAX_STEPS),
            StepCounter(),
        )
        try:
            theirs = rounds_best(lambda: collector_rate(today, num_envs * steps, 1), rounds)
        finally:
            today.close(raise_if_closed=False)
    path = "GymEnv" if num_envs == 1 else f"ParallelEnv({num_envs})"
    pool = envpool_rate(num_envs, steps, rng)
    report(
        f"Doom collection, {num_envs} engines, random policy, {steps} steps per engine, best of {rounds}",
        {
            f"raw ViZDoom loop over the same {num_envs} engines": raw,
            f"BatchedDoomEnv({num_envs}) + Collector": ours,
            f"BatchedDoomEnv({num_envs}, threads=1) + Collector": one_thread,
            f"today: {path} + Collector": theirs,
            f"EnvPool MyWayHome-v1 x{num_envs} (stock map, reference)": pool,
        },
        f"raw ViZDoom loop over the same {num_envs} engines",
        {f"BatchedDoomEnv({num_envs}) + Collector": 0.70},
    )
    print(f"  batched / today's path: {ours / theirs:.2f}x")


def grasp_collection(num_envs: int, steps: int, rounds: int, seed: int) -> None:
    task = grasp_task(metric=GridCell(key="ee_pose", cell_size=0.1), max_steps=30, env_kwargs=GRASP_KWARGS)
    batched = task.make_env(num_envs, seed)
    threaded = TransformedEnv(
        BatchedGraspEnv(num_envs=num_envs, seed=seed, max_steps=30, threads=2, **GRASP_KWARGS), StepCounter()
    )
    try:
        ours = rounds_best(lambda: collector_rate(batched, num_envs * steps, 1), rounds)
        two_threads = rounds_best(lambda: collector_rate(threaded, num_envs * steps, 1), rounds)
    finally:
        batched.close()
        threaded.close()
    rates = {
        f"BatchedGraspEnv({num_envs}) + Collector": ours,
        f"BatchedGraspEnv({num_envs}, threads=2) + Collector": two_threads,
    }
    for workers in sorted({1, num_envs}):
        with kept_torch_threads():
            today = TransformedEnv(
                make_grasp_env(
                    num_workers=workers,
                    seed=seed,
                    categorical_action_encoding=True,
                    mp_start_method="fork",
                    max_steps=30,
                    **GRASP_KWARGS,
                ),
                StepCounter(),
            )
            try:
                name = "GymEnv" if workers == 1 else f"ParallelEnv({workers})"
                rates[f"today: {name} + Collector"] = rounds_best(
                    lambda today=today, workers=workers: collector_rate(today, workers * steps, 1), rounds
                )
            finally:
                today.close(raise_if_closed=False)
    report(
        f"Grasp collection (64x64 pixels), random policy, {steps} steps per env, best of {rounds}",
        rates,
        f"BatchedGraspEnv({num_envs}) + Collector",
    )


def batched_evaluation(num_envs: int, episodes_per_slot: int, max_steps: int, seed: int) -> None:
    from torchrl_lp.models import MCConvQNet, make_q_value_actor

    task = doom_task(metric=GridCell(key="position", cell_size=32.0), max_steps=max_steps)
    torch.manual_seed(seed)
    net = MCConvQNet(num_actions=len(ACTIONS), in_channels=3, image_size=(64, 64))
    greedy = make_q_value_actor(net, num_actions=len(ACTIONS), in_key="pixels")
    rates = {}
    for slots in sorted({1, num_envs}):
        env = task.make_env(slots, seed)
        try:
            start = time.perf_counter()
            result = evaluate_success(env, greedy, episodes=episodes_per_slot * num_envs, max_steps=max_steps)
            rates[f"evaluate_success over {slots} slot(s)"] = result.frames / (time.perf_counter() - start)
        finally:
            env.close()
    report(
        f"Doom greedy evaluation, untrained MC network, {episodes_per_slot * num_envs} episodes of "
        f"<= {max_steps} steps",
        rates,
        "evaluate_success over 1 slot(s)",
    )


def end_to_end(quick: bool) -> None:
    runs = {"doom mc_lp": ["env=doom", "algo=mc_lp"], "grasp ppo_lp": ["env=grasp", "algo=ppo_lp"]}
    tiny = ["train.episodes=4", "eval.final_episodes=8", "eval.every=2", "eval.episodes=2"] if quick else []
    print(
        "\nEnd to end through recipes/train.py (training + the final evaluation)"
        f"{' (--quick: tiny runs)' if quick else ''}"
    )
    for name, overrides in runs.items():
        with tempfile.TemporaryDirectory(prefix="bench_e2e_") as run_dir:
            command = [
                sys.executable,
                str(ROOT / "recipes" / "train.py"),
                *overrides,
                *tiny,
                "progress=false",
                f"hydra.run.dir={run_dir}",
            ]
            print(f"  {' '.join(command[1:])}  [{load()}]")
            start = time.perf_counter()
            subprocess.run(
                command, check=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, stdout=subprocess.DEVNULL
            )
            seconds = time.perf_counter() - start
        target = E2E_TARGETS[name]
        print(
            f"  {name:14} {seconds:7.1f} s  (target <= {target:.0f} s alone on the machine: "
            f"{'met' if seconds <= target else 'missed'})  [{load()}]"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--num-envs", type=int, default=8, help="engines (slots) per batched env")
    parser.add_argument("--steps", type=int, default=300, help="agent steps per engine per measurement")
    parser.add_argument("--rounds", type=int, default=3, help="measurements per variant (the best is reported)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--e2e", action="store_true", help="also time a default doom MC-LP and grasp PPO-LP run")
    parser.add_argument("--quick", action="store_true", help="smoke run: 2 engines, few steps (figures mean nothing)")
    args = parser.parse_args()
    if args.quick:
        args.num_envs, args.steps, args.rounds = 2, 20, 1
    torch.set_num_threads(1)
    print(f"bench_experiments: {args.num_envs} engines, {load()}")
    doom_collection(args.num_envs, args.steps, args.rounds, args.seed)
    grasp_collection(args.num_envs, max(5, args.steps // 10), args.rounds, args.seed)
    batched_evaluation(args.num_envs, 1 if args.quick else 2, 20 if args.quick else DOOM_MAX_STEPS, args.seed)
    if args.e2e:
        end_to_end(args.quick)
    print(f"\ndone  [{load()}]")


if __name__ == "__main__":
    main()

"""Agent steps per second of the Doom two-route env: raw engine loop vs gymnasium env vs TorchRL, and 2 workers vs 1.

All four are measured in the same run with the env's default settings (RGB24 160x120 engine frames, frame skip 4,
uniformly random actions, reset on episode end). "Raw" drives the env's own ``DoomGame`` directly: ``make_action`` +
``get_state`` (frame and game variables) + ``new_episode`` when finished, i.e. the engine's cost with no Python
bookkeeping. Targets (issue 5): TorchRL-wrapped >= 50 % of raw; a 2-worker ``ParallelEnv`` >= 1.5x one worker.
On a 2-core machine shared with other jobs the parallel figure is bounded by the free cores: the load average is
printed next to it.

The multi-process alternative is measured too: a ``MultiSyncCollector`` with one env per worker process against a
``Collector`` on one env (TorchRL's random policy in both).

Run: ``python benchmarks/bench_doom.py [--steps 1000 --rounds 5]``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch
from torchrl.collectors import Collector, MultiSyncCollector

from torchrl_lp.envs.doom import ACTIONS, DoomTwoRoutesEnv, make_doom_env


class _Meter:
    """Wall-clock agent steps/s and this process's CPU time per step (the engine and workers are other processes)."""

    def __enter__(self):
        self.wall, self.cpu = time.perf_counter(), time.process_time()
        return self

    def stop(self, steps: int) -> tuple[float, float]:
        wall, cpu = time.perf_counter() - self.wall, time.process_time() - self.cpu
        return steps / wall, cpu / steps * 1e6

    def __exit__(self, *exc):
        return False


def raw_engine_rate(env: DoomTwoRoutesEnv, steps: int, rng: np.random.Generator) -> tuple[float, float]:
    """The engine alone, with the env's episode structure (new episode on death, timeout or reaching the goal)."""
    game, goal = env.game, env.scenario.geometry.goal
    buttons = [list(b) for _, b in ACTIONS]
    game.new_episode()
    with _Meter() as meter:
        for _ in range(steps):
            game.make_action(buttons[rng.integers(len(buttons))], env.frame_skip)
            state = None if game.is_episode_finished() else game.get_state()
            if state is None or goal.contains(*state.game_variables[:2]):
                game.new_episode()
        return meter.stop(steps)


def gym_rate(env: DoomTwoRoutesEnv, steps: int, rng: np.random.Generator) -> tuple[float, float]:
    env.reset()
    with _Meter() as meter:
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(int(rng.integers(len(ACTIONS))))
            if terminated or truncated:
                env.reset()
        return meter.stop(steps)


class _PresampledPolicy:
    """Uniformly random actions drawn before the timed loop, so that the policy costs as little as the raw loop's."""

    def __init__(self, env, steps: int):
        self._actions = env.full_action_spec["action"].rand((steps,))
        self._step = 0

    def __call__(self, td):
        td.set("action", self._actions[self._step])
        self._step += 1
        return td


def torchrl_rate(env, steps: int) -> tuple[float, float]:
    policy = _PresampledPolicy(env, steps)
    with _Meter() as meter:
        td = env.rollout(steps, policy, break_when_any_done=False)
        return meter.stop(td.numel())


def collector_rate(num_workers: int, frames_per_worker: int, seed: int) -> float:
    """Agent steps/s of a ``Collector`` (one env, in-process) or a ``MultiSyncCollector`` (one env per worker process),
    both with TorchRL's random policy, timed after the first batch (worker start-up)."""
    batch = 100 * num_workers
    kwargs = dict(policy=None, frames_per_batch=batch, total_frames=batch * (1 + frames_per_worker // 100))
    collector = (
        Collector(make_doom_env, **kwargs)
        if num_workers == 1
        else MultiSyncCollector([make_doom_env] * num_workers, **kwargs)
    )
    collector.set_seed(seed)
    try:
        batches = iter(collector)
        next(batches)
        start, frames = time.perf_counter(), 0
        for data in batches:
            frames += data.numel()
        return frames / (time.perf_counter() - start)
    finally:
        collector.shutdown()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=1000, help="agent steps per measurement (per worker)")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(args.seed)
    raw_env, gym_env = DoomTwoRoutesEnv(), DoomTwoRoutesEnv()
    raw_env.game.set_seed(args.seed)
    gym_env.reset(seed=args.seed)
    one, two = make_doom_env(seed=args.seed), make_doom_env(num_workers=2, seed=args.seed)
    names = ("raw engine loop", "gymnasium env", "TorchRL GymEnv", "TorchRL ParallelEnv(2)")
    try:
        for env in (one, two):
            env.rollout(20, break_when_any_done=False)  # warm-up: worker start, first reset, buffers
        print(f"cores: {os.cpu_count()}, load average before: {os.getloadavg()[0]:.2f}")
        rates = {name: [] for name in names}
        # Interleaved rounds, so that load from other jobs on shared cores hits every variant alike.
        for _ in range(args.rounds):
            rates[names[0]].append(raw_engine_rate(raw_env, args.steps, rng))
            rates[names[1]].append(gym_rate(gym_env, args.steps, rng))
            rates[names[2]].append(torchrl_rate(one, args.steps))
            rates[names[3]].append(torchrl_rate(two, args.steps))
    finally:
        for env in (raw_env, gym_env, one, two):
            env.close()
    # Median over rounds, and the best round (the least disturbed by other jobs).
    median = {name: float(np.median([r for r, _ in rates[name]])) for name in names}
    best = {name: max(r for r, _ in rates[name]) for name in names}
    cpu = {name: float(np.median([c for _, c in rates[name]])) for name in names}
    print(f"{'':24} {'median steps/s':>15} {'best steps/s':>13} {'main-process CPU us/step':>25}")
    for name in names:
        print(f"{name:24} {median[name]:15.0f} {best[name]:13.0f} {cpu[name]:25.0f}")
    raw, single = names[0], names[2]
    print(
        f"gymnasium / raw        : median {median[names[1]] / median[raw]:5.1%}, best {best[names[1]] / best[raw]:5.1%}"
    )
    print(
        f"TorchRL / raw          : median {median[single] / median[raw]:5.1%}, best {best[single] / best[raw]:5.1%}"
        "  (target >= 50%)"
    )
    print(
        f"2 workers / 1 worker   : median {median[names[3]] / median[single]:5.2f}x, "
        f"best {best[names[3]] / best[single]:5.2f}x  (target >= 1.5x)"
    )
    single_collector = collector_rate(1, args.steps, args.seed)
    multi_collector = collector_rate(2, args.steps, args.seed)
    print(f"Collector, 1 env       : {single_collector:8.0f} agent steps/s (random policy)")
    print(
        f"MultiSyncCollector, 2  : {multi_collector:8.0f} agent steps/s  ({multi_collector / single_collector:5.2f}x; "
        "target >= 1.5x)"
    )
    print(
        f"load average after: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores "
        "(other jobs on these cores lower every figure and the parallel speed-up most)"
    )


if __name__ == "__main__":
    main()

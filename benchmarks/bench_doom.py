"""Agent steps per second of the Doom two-route env: raw engine loop vs gymnasium env vs TorchRL, and 2 workers vs 1.

All four are measured in the same run with the env's default settings (RGB24 160x120 engine frames, frame skip 4,
uniformly random actions, reset on episode end). "Raw" drives the env's own ``DoomGame`` directly: ``make_action`` +
``get_state`` (frame and game variables) + ``new_episode`` when finished, i.e. the engine's cost with no Python
bookkeeping. Targets (issue 5): TorchRL-wrapped >= 50 % of raw; a 2-worker ``ParallelEnv`` >= 1.5x one worker.
On a 2-core machine shared with other jobs the parallel figure is bounded by the free cores: the load average is
printed next to it.

Run: ``python benchmarks/bench_doom.py [--steps 3000]``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from torchrl_lp.envs.doom import ACTIONS, DoomTwoRoutesEnv, make_doom_env


def raw_engine_rate(env: DoomTwoRoutesEnv, steps: int, rng: np.random.Generator) -> float:
    """The engine alone, with the env's episode structure (new episode on death, timeout or reaching the goal)."""
    game, goal = env.game, env.scenario.geometry.goal
    buttons = [list(b) for _, b in ACTIONS]
    game.new_episode()
    start = time.perf_counter()
    for _ in range(steps):
        game.make_action(buttons[rng.integers(len(buttons))], env.frame_skip)
        state = None if game.is_episode_finished() else game.get_state()
        if state is None or goal.contains(*state.game_variables[:2]):
            game.new_episode()
    return steps / (time.perf_counter() - start)


def gym_rate(env: DoomTwoRoutesEnv, steps: int, rng: np.random.Generator) -> float:
    env.reset()
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(int(rng.integers(len(ACTIONS))))
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def torchrl_rate(env, steps: int) -> float:
    start = time.perf_counter()
    td = env.rollout(steps, break_when_any_done=False)
    return td.numel() / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=1500, help="agent steps per measurement (per worker)")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds; the median of each is reported")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(args.seed)
    raw_env, gym_env = DoomTwoRoutesEnv(), DoomTwoRoutesEnv()
    raw_env.game.set_seed(args.seed)
    gym_env.reset(seed=args.seed)
    one, two = make_doom_env(seed=args.seed), make_doom_env(num_workers=2, seed=args.seed)
    try:
        for env in (one, two):
            env.rollout(20, break_when_any_done=False)  # warm-up: worker start, first reset, buffers
        rates = {"raw": [], "gym": [], "torchrl": [], "parallel": []}
        print(f"cores: {os.cpu_count()}, load average before: {os.getloadavg()[0]:.2f}")
        # Interleaved rounds: load from other jobs on the shared cores then hits every variant alike.
        for _ in range(args.rounds):
            rates["raw"].append(raw_engine_rate(raw_env, args.steps, rng))
            rates["gym"].append(gym_rate(gym_env, args.steps, rng))
            rates["torchrl"].append(torchrl_rate(one, args.steps))
            rates["parallel"].append(torchrl_rate(two, args.steps))
    finally:
        for env in (raw_env, gym_env, one, two):
            env.close()
    raw, gym_, single, parallel = (float(np.median(rates[k])) for k in ("raw", "gym", "torchrl", "parallel"))
    print(f"raw engine loop      : {raw:8.0f} agent steps/s")
    print(f"gymnasium env        : {gym_:8.0f} agent steps/s  ({gym_ / raw:5.1%} of raw)")
    print(f"TorchRL GymEnv       : {single:8.0f} agent steps/s  ({single / raw:5.1%} of raw; target >= 50%)")
    print(f"TorchRL ParallelEnv 2: {parallel:8.0f} agent steps/s  ({parallel / single:5.2f}x one worker; target >= 1.5x)")
    print(f"load average after: {os.getloadavg()[0]:.2f} (other jobs on these cores lower the parallel speed-up)")


if __name__ == "__main__":
    main()

"""Steps per second of the batched SlipCliffEnv against gymnasium's CliffWalking, measured in the same run.

Targets (issue 3): >= 10 M env steps/s at B = 4096 with random actions, and >= 1000x
``GymEnv("CliffWalking-v1").rollout``.
Four paths of SlipCliffEnv are timed, so the report can say which one meets the target:

- ``_step``: the raw batched transition (what the env itself costs);
- ``env.step``: TorchRL's public step (adds key checks and the ``"next"`` nesting);
- ``env.step_and_maybe_reset``: the public step plus the partial reset of finished envs (a collector's inner loop);
- ``env.rollout``: the public rollout with auto-reset and stacking (random actions from the action spec).

Each figure is the best of ``--repeats`` timings (the machine is shared). Run:
``python benchmarks/bench_cliff_env.py [--batch 4096] [--steps 2000] [--repeats 5]``.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

import gymnasium as gym  # noqa: E402
import torch  # noqa: E402
from _timing import best_times  # noqa: E402
from torchrl.envs import GymEnv  # noqa: E402

from torchrl_lp.envs import SlipCliffEnv  # noqa: E402


def _best(fn, repeats: int) -> float:
    return best_times(fn, repeats=repeats)[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batch", type=int, default=4096)
    parser.add_argument("--steps", type=int, default=2000, help="batched steps per timing of _step / env.step")
    parser.add_argument("--rollout-steps", type=int, default=100, help="length of each timed env.rollout")
    parser.add_argument("--gym-steps", type=int, default=2000, help="steps per timing of the gymnasium baselines")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    batch, steps = args.batch, args.steps

    env = SlipCliffEnv(batch_size=[batch], seed=0)
    # A pool of random action batches, drawn up front so that the loops time the env, not the sampling.
    action_pool = torch.randint(0, 4, (64, batch))
    td = env.reset()

    def raw_steps() -> None:
        for i in range(steps):
            td.set("action", action_pool[i % 64])
            env._step(td)

    def public_steps() -> None:
        for i in range(steps):
            td.set("action", action_pool[i % 64])
            env.step(td)

    def public_steps_with_reset() -> None:
        current = env.reset()
        for i in range(steps):
            current.set("action", action_pool[i % 64])
            _, current = env.step_and_maybe_reset(current)

    def rollout() -> None:
        env.rollout(args.rollout_steps, break_when_any_done=False)

    results = {
        "SlipCliffEnv._step (raw)": batch * steps / _best(raw_steps, args.repeats),
        "SlipCliffEnv.step (public)": batch * steps / _best(public_steps, args.repeats),
        "SlipCliffEnv.step_and_maybe_reset": batch * steps / _best(public_steps_with_reset, args.repeats),
        "SlipCliffEnv.rollout (auto-reset)": batch * args.rollout_steps / _best(rollout, args.repeats),
    }

    gym_env = GymEnv("CliffWalking-v1")
    gym_env.set_seed(0)
    gymenv_rate = args.gym_steps / _best(
        lambda: gym_env.rollout(args.gym_steps, break_when_any_done=False), args.repeats
    )
    raw_gym = gym.make("CliffWalking-v1")
    raw_gym.reset(seed=0)
    raw_gym.action_space.seed(0)

    def raw_gym_loop() -> None:
        for _ in range(args.gym_steps):
            _, _, terminated, truncated, _ = raw_gym.step(raw_gym.action_space.sample())
            if terminated or truncated:
                raw_gym.reset()

    raw_gym_rate = args.gym_steps / _best(raw_gym_loop, args.repeats)

    print(f"SlipCliffEnv at B={batch}, random actions, torch threads=1, best of {args.repeats}")
    print(f"{'path':40s} {'steps/s':>14s} {'x GymEnv.rollout':>17s} {'x raw gym loop':>15s}")
    for name, rate in results.items():
        print(f"{name:40s} {rate:14,.0f} {rate / gymenv_rate:17,.0f} {rate / raw_gym_rate:15,.1f}")
    print(
        f"{'GymEnv(CliffWalking-v1).rollout':40s} {gymenv_rate:14,.0f} {1.0:17,.0f} {gymenv_rate / raw_gym_rate:15,.3f}"
    )
    print(
        f"{'raw gymnasium CliffWalking-v1 loop':40s} {raw_gym_rate:14,.0f} "
        f"{raw_gym_rate / gymenv_rate:17,.0f} {1.0:15,.1f}"
    )
    print()
    for name, rate in results.items():
        meets_rate = "meets" if rate >= 10e6 else "misses"
        meets_ratio = "meets" if rate >= 1000 * gymenv_rate else "misses"
        print(f"{name}: {meets_rate} the 10 M steps/s target, {meets_ratio} the 1000x GymEnv.rollout target")


if __name__ == "__main__":
    main()

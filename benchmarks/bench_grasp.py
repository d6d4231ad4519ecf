"""Throughput of the Jaco2 grasping env: with and without images, proxy vs stock-mesh rendering, 1 vs 2 processes.

Run ``python benchmarks/bench_grasp.py`` (``--steps`` per measurement, default 600). Every figure comes from this run;
the ratios compare against the baseline measured in the same run. Random discrete actions under a fixed seed; episode
resets are included in the step rates.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from torchrl_lp.envs.grasp import JacoGraspEnv, make_grasp_env


def gym_steps_per_second(steps: int, **env_kwargs) -> float:
    """Raw gymnasium steps/s of one env (in this process)."""
    env = JacoGraspEnv(**env_kwargs)
    rng = np.random.default_rng(0)
    try:
        env.reset(seed=0)
        env.step(0)  # first IK solves are cached; warm the cache a little before timing
        start = time.perf_counter()
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(int(rng.integers(env.action_space.n)))
            if terminated or truncated:
                env.reset()
        return steps / (time.perf_counter() - start)
    finally:
        env.close()


def render_ms(frames: int, renderer: str, size: int = 64) -> float:
    """Milliseconds per camera frame of the start scene."""
    env = JacoGraspEnv(renderer=renderer)
    try:
        env.reset(seed=0)
        scene = env._scene
        scene.render(size, size)
        start = time.perf_counter()
        for _ in range(frames):
            scene.render(size, size)
        return 1e3 * (time.perf_counter() - start) / frames
    finally:
        env.close()


def torchrl_steps_per_second(steps: int, num_workers: int, **env_kwargs) -> float:
    """Env steps/s (summed over workers) of ``make_grasp_env(...).rollout`` with random actions."""
    env = make_grasp_env(num_workers=num_workers, seed=0, mp_start_method="fork", **env_kwargs)
    try:
        env.rollout(5, break_when_any_done=False)
        rollout_len = max(1, steps // num_workers)
        start = time.perf_counter()
        env.rollout(rollout_len, break_when_any_done=False)
        return rollout_len * num_workers / (time.perf_counter() - start)
    finally:
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=600)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    steps = args.steps

    proxy_ms = render_ms(steps // 2, "proxy")
    mesh_ms = render_ms(max(20, steps // 20), "mesh")
    print(
        f"camera frame 64x64     proxy {proxy_ms:7.2f} ms   stock meshes {mesh_ms:7.2f} ms   "
        f"speed-up x{mesh_ms / proxy_ms:.1f}"
    )

    state = gym_steps_per_second(steps, obs_mode="state")
    proxy = gym_steps_per_second(steps, obs_mode="pixels", renderer="proxy")
    mesh = gym_steps_per_second(max(40, steps // 10), obs_mode="pixels", renderer="mesh")
    print("gymnasium env, 1 process (steps/s)")
    print(f"  state vector           {state:8.0f}")
    print(f"  pixels, proxy render   {proxy:8.0f}   x{proxy / state:.2f} of state")
    print(f"  pixels, stock meshes   {mesh:8.0f}   x{mesh / state:.2f} of state, proxy x{proxy / mesh:.1f} faster")

    print("torchrl make_grasp_env rollout (env steps/s, all workers)")
    results = {}
    for obs_mode in ("state", "pixels"):
        for workers in (1, 2):
            results[obs_mode, workers] = torchrl_steps_per_second(steps, workers, obs_mode=obs_mode)
        one, two = results[obs_mode, 1], results[obs_mode, 2]
        print(f"  {obs_mode:6}  1 worker {one:8.0f}   2 workers {two:8.0f}   x{two / one:.2f}")
    print(f"  pixels/state at 1 worker x{results['pixels', 1] / results['state', 1]:.2f}")


if __name__ == "__main__":
    main()

"""How much of the scripted doom routes each loop metric masks: the 32-unit cell (GridCell) against the cell entered
again after leaving it (GridCellRevisits, which does not count turning in place as a loop).

    python benchmarks/doom_loop_metric.py --episodes 6  # run from a scratch directory (ViZDoom writes _vizdoom.ini)

Prints, per controller (the scripted short route through the monster's corridor, the scripted detour, a uniformly
random policy) and metric, the masked fraction of all steps and the steps per episode. A route without a real return
to a cell should lose almost nothing under the new metric.
"""

import argparse
import os

import torch
from tensordict import TensorDict

from torchrl_lp.envs.doom import DoomTwoRoutesEnv
from torchrl_lp.envs.doom.calibration import RandomController, WaypointController
from torchrl_lp.transforms import GridCell, GridCellRevisits, metric_loop_mask

CELL = 32.0  # recipes/conf/env/doom.yaml's cell_size


def positions(env, controller, *, episodes: int, seed: int) -> TensorDict:
    """The (x, y) of every step of ``episodes`` episodes, with ``("next", "done")`` on each episode's last step."""
    xy, done = [], []
    for episode in range(episodes):
        obs, info = env.reset(seed=seed + episode)
        controller.reset()
        while True:
            xy.append(torch.as_tensor(obs["position"], dtype=torch.float32))
            obs, _, terminated, truncated, info = env.step(controller(obs, info))
            done.append(terminated or truncated)
            if done[-1]:
                break
    return TensorDict({"position": torch.stack(xy), ("next", "done"): torch.tensor(done).unsqueeze(-1)}, [len(xy)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--controllers",
        nargs="+",
        default=["short_route", "detour", "random"],
        choices=["short_route", "detour", "random"],
    )
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f}")
    env = DoomTwoRoutesEnv()
    try:
        geometry = env.scenario.geometry
        controllers = {
            "short_route": WaypointController(geometry.short_route),
            "detour": WaypointController(geometry.long_route),
            "random": RandomController(seed=args.seed),
        }
        metrics = {
            "GridCell (old)": GridCell("position", cell_size=CELL),
            "GridCellRevisits (new)": GridCellRevisits("position", cell_size=CELL),
        }
        print(f"{'controller':<12} {'steps/ep':>8} " + " ".join(f"{name:>24}" for name in metrics))
        for name in args.controllers:
            controller = controllers[name]
            steps = positions(env, controller, episodes=args.episodes, seed=args.seed)
            done = steps["next", "done"].squeeze(-1)
            masked = [1.0 - metric_loop_mask(metric, steps, done).float().mean().item() for metric in metrics.values()]
            print(f"{name:<12} {steps.shape[0] / args.episodes:8.1f} " + " ".join(f"{m:23.1%} " for m in masked))
    finally:
        env.close()


if __name__ == "__main__":
    main()

"""Documentation figures of the Doom two-route env: a top-down map sketch and sample observations.

Run ``python -m torchrl_lp.plotting.doom docs`` to write ``docs/doom_map.png`` and ``docs/doom_observation.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from torchrl_lp.envs.doom.calibration import WaypointController  # noqa: E402
from torchrl_lp.envs.doom.env import DoomTwoRoutesEnv  # noqa: E402
from torchrl_lp.envs.doom.mapgen import DoomMapConfig, MapGeometry, build_geometry  # noqa: E402

__all__ = ["plot_map", "plot_observations"]

_FILL = {"room": "#d9d9d9", "corridor": "#eeeeee", "goal": "#9ecae1", "alcove": "#bdbdbd"}


def plot_map(geometry: MapGeometry, path: str | Path) -> None:
    """Top-down sketch: sectors, the risk area (the monster's corridor), the monster, the start and both routes."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for rect, style in geometry.sectors:
        ax.add_patch(
            Rectangle(
                (rect.x0, rect.y0),
                rect.x1 - rect.x0,
                rect.y1 - rect.y0,
                facecolor=_FILL[style],
                edgecolor="black",
                linewidth=1,
            )
        )
    risk = geometry.risk_area
    ax.add_patch(
        Rectangle(
            (risk.x0, risk.y0),
            risk.x1 - risk.x0,
            risk.y1 - risk.y0,
            facecolor="red",
            alpha=0.25,
            label="risk_area (monster's corridor)",
        )
    )
    for route, colour, label in (
        (geometry.short_route, "tab:red", "short route"),
        (geometry.long_route, "tab:green", "long route"),
    ):
        xs, ys = zip(*route)
        ax.plot(xs, ys, "--", color=colour, label=label)
    ax.plot(*geometry.monster, "kv", markersize=10, label="monster")
    ax.plot(*geometry.start, "k>", markersize=10, label="start")
    ax.text(*geometry.goal.center, "GOAL", ha="center", va="center", fontsize=12)
    bounds = geometry.bounds
    ax.set_xlim(bounds.x0 - 32, bounds.x1 + 32)
    ax.set_ylim(bounds.y0 - 32, bounds.y1 + 32)
    ax.set_aspect("equal")
    ax.set_xlabel("x (map units)")
    ax.set_ylabel("y (map units)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=3, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_observations(path: str | Path, *, seed: int = 0) -> None:
    """The policy's 64x64 ``pixels`` at the start, looking up the detour, and at the monster (engine frame)."""
    # Damage 1: the monster still fires, but hits barely tint the screen red.
    env = DoomTwoRoutesEnv(render_mode="rgb_array", config={"monster_damage": 1})
    try:
        obs, info = env.reset(seed=seed)
        panels = [(obs["pixels"], "pixels: start, facing east")]
        while info["angle"] < 85:
            obs, _, _, _, info = env.step(1)  # turn left, towards the detour
        panels.append((obs["pixels"], "pixels: start, facing north"))
        geometry = env.scenario.geometry
        obs, info = env.reset(seed=seed)
        controller = WaypointController([(geometry.monster[0] - 96, geometry.start[1])], reach_radius=24)
        for _ in range(40):
            obs, _, _, _, info = env.step(controller(obs, info))
            if obs["position"][0] > geometry.monster[0] - 120:
                break
        for _ in range(2):
            obs, _, _, _, info = env.step(2)  # turn right, towards the alcove
        panels.append((env.render(), "engine frame: the monster's alcove"))
    finally:
        env.close()
    fig, axes = plt.subplots(1, 3, figsize=(9, 3))
    for ax, (image, title) in zip(axes, panels):
        ax.imshow(image)
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("directory", type=Path)
    args = parser.parse_args(argv)
    args.directory.mkdir(parents=True, exist_ok=True)
    plot_map(build_geometry(DoomMapConfig()), args.directory / "doom_map.png")
    plot_observations(args.directory / "doom_observation.png")


if __name__ == "__main__":
    main()

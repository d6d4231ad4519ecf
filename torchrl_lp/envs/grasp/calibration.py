"""Scripted risky and safe controllers for :class:`~torchrl_lp.envs.grasp.env.JacoGraspEnv` and their route statistics.

Run ``python -m torchrl_lp.envs.grasp.calibration --episodes 2000 --random-policy`` to print the success / collision
rates (95 % Wilson intervals), the mean length of successful episodes and the measured disturbance rate per noisy
step, for both routes under the env's defaults (``--grasp-mode manual`` for the manual grasp). The defaults
(``p_noise=0.2``, ``disturbance_steps=1``, the default :class:`~torchrl_lp.envs.grasp.scene.GraspLayout`) were tuned
with it; measured (2000 episodes per route, seeds 0..1999)::

    route                   success     collision [95% Wilson]  truncated  steps  p_noise est
    risky                     0.662     0.338 [0.318, 0.359]      0.000    5.2        0.197
    safe                      1.000     0.000 [0.000, 0.002]      0.000   11.0          nan
    random                    0.001     0.833 [0.815, 0.848]      0.167   15.0        0.195
    random, random start      0.044     0.755 [0.736, 0.773]      0.201   12.3        0.250

(manual grasp: the same rates, 8.2 and 14.0 steps; the random rows: uniformly random actions from the fixed start
and from ``start="random"``, the exploration baseline). Targets: risky 25-50 % collisions, safe < 2 %, safe route
>= 1.5x the risky one's steps (11 / 5.2 = 2.1x). "p_noise est" is disturbances per step taken inside the noisy area;
it sits slightly below 0.2 because a disturbance often ends the episode, which stops the count (the unbiased check,
at a fixed number of steps, is in ``tests/test_grasp_env.py``).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from torchrl_lp.envs.grasp.env import ACTION_NAMES, GRASP_ACTION, GRASP_MODES, JacoGraspEnv
from torchrl_lp.envs.grasp.scene import GraspLayout
from torchrl_lp.evaluation import wilson_interval
from torchrl_lp.evaluation.success import POSITIVE_ERR

__all__ = [
    "RandomController",
    "RouteStats",
    "WaypointController",
    "risky_controller",
    "run_controller",
    "safe_controller",
]

_UP = ACTION_NAMES.index("+z")


class WaypointController:
    """Visit waypoints one axis move at a time, then grasp and lift: a closed-loop scripted policy on ``ee_pose``.

    Each step moves along the axis with the largest error to the current waypoint (ties: x, then y, then z); a
    waypoint counts as reached when every axis is within ``tolerance``. After the last waypoint it grasps, once
    holding the object it moves up. Disturbances are corrected since the error is measured from the actual pose.

    Args:
        waypoints: end-effector positions to visit in order; the last one is where the grasp happens.

    Keyword Args:
        tolerance: per-axis distance that counts as reached, metres; just over half a step by default.

    Examples:
        >>> controller = WaypointController([(0.45, 0.15, 0.23)], tolerance=0.03)
        >>> ACTION_NAMES[controller.act(np.array([0.45, -0.15, 0.23]), grasped=False)]
        '+y'
    """

    WAYPOINTS_ERR = "waypoints must be a non-empty sequence of (x, y, z), got shape {shape}."

    def __init__(self, waypoints: Sequence[Sequence[float]], *, tolerance: float = 0.03) -> None:
        waypoints = np.asarray(waypoints, dtype=np.float64)
        if waypoints.ndim != 2 or waypoints.shape[0] == 0 or waypoints.shape[1] != 3:
            raise ValueError(self.WAYPOINTS_ERR.format(shape=waypoints.shape))
        self.waypoints = waypoints
        self.tolerance = float(tolerance)
        self._next = 0

    def reset(self) -> None:
        """Start again from the first waypoint."""
        self._next = 0

    def act(self, ee_pose: np.ndarray, *, grasped: bool) -> int:
        """The discrete action for the current end-effector position."""
        if grasped:
            return _UP
        while self._next < len(self.waypoints):
            error = self.waypoints[self._next] - ee_pose
            if np.all(np.abs(error) <= self.tolerance):
                self._next += 1
                continue
            axis = int(np.argmax(np.abs(error)))
            return 2 * axis + (0 if error[axis] > 0 else 1)
        # At the grasp point; a disturbance after arrival sends the hand back through the last waypoint.
        if np.any(np.abs(self.waypoints[-1] - ee_pose) > self.tolerance):
            self._next = len(self.waypoints) - 1
            return self.act(ee_pose, grasped=grasped)
        return GRASP_ACTION


class RandomController:
    """Uniformly random discrete actions (a seeded generator): the exploration baseline.

    Examples:
        >>> RandomController(seed=0).act(np.zeros(3), grasped=False) in range(len(ACTION_NAMES))
        True
    """

    def __init__(self, *, seed: int = 0) -> None:
        self._rng = np.random.default_rng(seed)

    def reset(self) -> None:
        """Nothing to reset: the generator runs on across episodes."""

    def act(self, ee_pose: np.ndarray, *, grasped: bool) -> int:
        return int(self._rng.integers(len(ACTION_NAMES)))


def _approach(layout: GraspLayout, grasp_mode: str) -> list[tuple[float, float, float]]:
    """The last waypoints: above the cube at the start height, and for a manual grasp down at the cube."""
    x, y, _ = layout.object_center
    above = [(x, y, layout.start[2])]
    if grasp_mode not in GRASP_MODES:
        raise ValueError(JacoGraspEnv.CHOICE_ERR.format(name="grasp_mode", choices=GRASP_MODES, value=grasp_mode))
    return above if grasp_mode == "primitive" else above + [(x, y, layout.workspace_min[2])]


def risky_controller(layout: GraspLayout | None = None, *, grasp_mode: str = "primitive") -> WaypointController:
    """Straight over the wall at the start height (through the noisy area) to the cube, then grasp (and lift)."""
    layout = layout if layout is not None else GraspLayout()
    return WaypointController(_approach(layout, grasp_mode), tolerance=0.6 * layout.step)


def safe_controller(layout: GraspLayout | None = None, *, grasp_mode: str = "primitive") -> WaypointController:
    """Around the wall's inner end, a step clear of the wall and outside the noisy area, then grasp (and lift)."""
    layout = layout if layout is not None else GraspLayout()
    detour_x = layout.wall_min[0] - layout.step
    height = layout.start[2]
    waypoints = [(detour_x, layout.start[1], height), (detour_x, layout.object_center[1], height)]
    return WaypointController(waypoints + _approach(layout, grasp_mode), tolerance=0.6 * layout.step)


@dataclass(frozen=True)
class RouteStats:
    """Outcome counts of ``episodes`` scripted episodes.

    Attributes:
        episodes, successes, collisions, truncations: counts.
        mean_steps: mean episode length over all episodes.
        mean_steps_success: mean length of the successful ones (``nan`` without any).
        disturbances, noisy_steps: disturbances applied and steps taken inside the noisy area (their ratio estimates
            ``p_noise``).
    """

    episodes: int
    successes: int
    collisions: int
    truncations: int
    mean_steps: float
    mean_steps_success: float
    disturbances: int
    noisy_steps: int

    @property
    def success_rate(self) -> float:
        return self.successes / self.episodes

    @property
    def collision_rate(self) -> float:
        return self.collisions / self.episodes

    def collision_interval(self, *, confidence: float = 0.95) -> tuple[float, float]:
        return wilson_interval(self.collisions, self.episodes, confidence=confidence)

    def success_interval(self, *, confidence: float = 0.95) -> tuple[float, float]:
        return wilson_interval(self.successes, self.episodes, confidence=confidence)


def run_controller(
    controller: WaypointController | RandomController,
    *,
    episodes: int,
    seed: int = 0,
    env: JacoGraspEnv | None = None,
    **env_kwargs,
) -> RouteStats:
    """Run ``controller`` for ``episodes`` episodes (episode ``i`` reset with seed ``seed + i``) and count outcomes.

    Args:
        controller: the scripted policy.

    Keyword Args:
        episodes: number of episodes, >= 1.
        seed: seed of the first episode.
        env: an env to reuse (left open); a state-mode env built from ``env_kwargs`` (and closed) when ``None``.
        **env_kwargs: :class:`JacoGraspEnv` keyword arguments.

    Examples:
        >>> stats = run_controller(safe_controller(), episodes=2, obs_mode="state")
        >>> stats.successes, stats.collisions, stats.mean_steps
        (2, 0, 11.0)
    """
    if episodes < 1:
        raise ValueError(POSITIVE_ERR.format(name="episodes", value=episodes))
    own_env = env is None
    if own_env:
        env = JacoGraspEnv(**{"obs_mode": "state", **env_kwargs})
    successes = collisions = truncations = disturbances = noisy_steps = 0
    lengths, success_lengths = [], []
    try:
        for episode in range(episodes):
            obs, info = env.reset(seed=seed + episode)
            controller.reset()
            steps = 0
            while True:
                in_noisy_area = bool(obs["risk_area"][0])
                action = controller.act(obs["ee_pose"].astype(np.float64), grasped=info["grasped"])
                obs, reward, terminated, truncated, info = env.step(action)
                steps += 1
                noisy_steps += in_noisy_area
                disturbances += info["disturbed"]
                if terminated or truncated:
                    break
            lengths.append(steps)
            collisions += info["collision"]
            truncations += truncated
            if reward > 0:
                successes += 1
                success_lengths.append(steps)
    finally:
        if own_env:
            env.close()
    return RouteStats(
        episodes=episodes,
        successes=successes,
        collisions=collisions,
        truncations=truncations,
        mean_steps=float(np.mean(lengths)),
        mean_steps_success=float(np.mean(success_lengths)) if success_lengths else float("nan"),
        disturbances=disturbances,
        noisy_steps=noisy_steps,
    )


def main(argv: Sequence[str] | None = None) -> None:
    """Print both routes' statistics under the env defaults (or the given overrides)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--p-noise", type=float, default=None)
    parser.add_argument("--disturbance-steps", type=int, default=None)
    parser.add_argument("--grasp-mode", choices=GRASP_MODES, default="primitive")
    parser.add_argument("--random-policy", action="store_true", help="also run uniformly random actions")
    args = parser.parse_args(argv)
    env_kwargs = {"obs_mode": "state", "grasp_mode": args.grasp_mode}
    if args.p_noise is not None:
        env_kwargs["p_noise"] = args.p_noise
    if args.disturbance_steps is not None:
        env_kwargs["disturbance_steps"] = args.disturbance_steps
    print(f"{args.episodes} episodes per route, seeds {args.seed}..{args.seed + args.episodes - 1}, env {env_kwargs}")
    # steps: mean length of the successful episodes.
    header = ("route", "success", "collision [95% Wilson]", "truncated", "steps", "p_noise est")
    print(f"{header[0]:22} {header[1]:>8} {header[2]:>26} {header[3]:>10} {header[4]:>6} {header[5]:>12}")
    runs = {
        "risky": (risky_controller(grasp_mode=args.grasp_mode), {}),
        "safe": (safe_controller(grasp_mode=args.grasp_mode), {}),
    }
    if args.random_policy:
        runs["random"] = (RandomController(seed=args.seed), {})
        runs["random, random start"] = (RandomController(seed=args.seed), {"start": "random"})
    for name, (controller, extra_kwargs) in runs.items():
        stats = run_controller(controller, episodes=args.episodes, seed=args.seed, **env_kwargs, **extra_kwargs)
        low, high = stats.collision_interval()
        noise = stats.disturbances / stats.noisy_steps if stats.noisy_steps else float("nan")
        print(
            f"{name:22} {stats.success_rate:8.3f} {stats.collision_rate:9.3f} [{low:.3f}, {high:.3f}] "
            f"{stats.truncations / stats.episodes:10.3f} {stats.mean_steps_success:6.1f} {noise:12.3f}"
        )


if __name__ == "__main__":
    main()

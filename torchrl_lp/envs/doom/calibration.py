"""Calibration of the Doom two-route task: scripted short-route / long-route controllers and a uniformly random policy.

The scripted controllers steer with the privileged position and angle along the map's waypoints; each reports the
success, death and timeout rates over N seeded episodes (episode ``i`` is ``reset(seed=seed + i)``), with 95 % Wilson
score intervals. Run ``python -m torchrl_lp.envs.doom.calibration --episodes 200`` to print the table.

Measured with the defaults (``DoomMapConfig()``: corridor 512, alcove 128 wide x 64 deep, bullet damage 9 x U{1,2,3},
skill 3, initial health U{100..130}, timeout 2100 tics = 525 agent steps), 200 episodes, seeds 0..199::

    controller                  success                  death                timeout  steps/ep
    short_route    54.5% [47.6%, 61.3%]   45.5% [38.7%, 52.4%]    0.0% [ 0.0%,  1.9%]      23.5
    long_route   100.0% [98.1%, 100.0%]    0.0% [ 0.0%,  1.9%]    0.0% [ 0.0%,  1.9%]      72.0
    random         8.5% [ 5.4%, 13.2%]   81.0% [75.0%, 85.8%]   10.5% [ 7.0%, 15.5%]     127.1

(seeds 1000..1299: short-route death 45.0 % [39.5, 50.7], long route 0 deaths, random success 9.0 % [6.3, 12.8]).
The random policy dies mostly in the corridor; 12 of its 17 successes went through it. Tuning (40-200 episodes each):
the death rate is steep in the monster's window. Corridor 384, alcove 64 wide, no extra health: damage 7 -> 0 %,
alcove 32 deep -> 93 %. Corridor 512, alcove 128 wide: health +U{0..50} with damage 9 -> 36 %, damage 10 -> 58 %;
health +U{0..30} with damage 9 -> 45 % (the default). The 512 corridor keeps the window the monster sees through its
alcove's mouth inside the corridor (at 384 it reaches into the start room). A 1400-tic timeout gave random success
6.0 % [3.5, 10.2], 1050 tics 3.5 % [1.7, 7.0].

Examples:
    >>> from torchrl_lp.envs.doom import DoomTwoRoutesEnv
    >>> from torchrl_lp.envs.doom.calibration import WaypointController, run_episodes
    >>> env = DoomTwoRoutesEnv()
    >>> stats = run_episodes(env, WaypointController(env.scenario.geometry.long_route), episodes=2, seed=0)
    >>> stats.episodes, stats.successes
    (2, 2)
    >>> env.close()
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np

from torchrl_lp.envs.doom.env import ACTIONS, DoomTwoRoutesEnv
from torchrl_lp.envs.doom.mapgen import DoomMapConfig
from torchrl_lp.evaluation import wilson_interval

__all__ = ["EpisodeStats", "RandomController", "WaypointController", "calibrate", "run_episodes"]

UNKNOWN_FIELD_ERR = "unknown DoomMapConfig field {name!r}; valid: {valid}"

_ACTION = {name: index for index, (name, _) in enumerate(ACTIONS)}


class WaypointController:
    """Steer through ``waypoints`` with the privileged position (``obs["position"]``) and angle (``info["angle"]``).

    Turns in place while the heading error exceeds ``turn_in_place_deg``, turns while walking above ``tolerance_deg``,
    walks straight otherwise; a waypoint counts as reached within ``reach_radius`` map units.

    Args:
        waypoints: ``(x, y)`` points from the start to the goal, e.g. ``MapGeometry.short_route``.
        reach_radius: distance at which the next waypoint becomes the target.
        tolerance_deg: heading error tolerated while walking straight.
        turn_in_place_deg: heading error above which the controller stops to turn.
    """

    WAYPOINTS_ERR = "WaypointController needs at least one waypoint."

    def __init__(
        self, waypoints, *, reach_radius: float = 40.0, tolerance_deg: float = 5.0, turn_in_place_deg: float = 30.0
    ):
        self.waypoints = [tuple(map(float, point)) for point in waypoints]
        if not self.waypoints:
            raise ValueError(self.WAYPOINTS_ERR)
        self.reach_radius = reach_radius
        self.tolerance_deg = tolerance_deg
        self.turn_in_place_deg = turn_in_place_deg
        self._next = 0

    def reset(self) -> None:
        self._next = 0

    def __call__(self, obs, info) -> int:
        x, y = (float(v) for v in obs["position"])
        last = len(self.waypoints) - 1
        while self._next < last and math.dist((x, y), self.waypoints[self._next]) < self.reach_radius:
            self._next += 1
        target_x, target_y = self.waypoints[self._next]
        heading = math.degrees(math.atan2(target_y - y, target_x - x))
        error = (heading - info["angle"] + 180.0) % 360.0 - 180.0  # > 0: target is to the left (counter-clockwise)
        if abs(error) > self.turn_in_place_deg:
            return _ACTION["turn_left" if error > 0 else "turn_right"]
        if abs(error) > self.tolerance_deg:
            return _ACTION["forward_left" if error > 0 else "forward_right"]
        return _ACTION["forward"]


class RandomController:
    """A uniformly random policy over the env's actions, seeded.

    Examples:
        >>> policy, same = RandomController(seed=0), RandomController(seed=0)
        >>> [policy(None, None) for _ in range(5)] == [same(None, None) for _ in range(5)]
        True
    """

    def __init__(self, *, seed: int):
        self._rng = np.random.default_rng(seed)

    def reset(self) -> None:
        """Random draws continue across episodes (episodes differ); the seed fixes the whole sequence."""

    def __call__(self, obs, info) -> int:
        return int(self._rng.integers(len(ACTIONS)))


@dataclasses.dataclass
class EpisodeStats:
    """Outcome counts over ``episodes`` episodes; ``risky_successes`` counts successes that went through
    ``risk_area``."""

    episodes: int = 0
    successes: int = 0
    deaths: int = 0
    timeouts: int = 0
    risky_successes: int = 0
    steps: int = 0

    def rate(self, outcome: str) -> tuple[float, float, float]:
        """``(rate, wilson_low, wilson_high)`` of ``outcome`` in ``successes`` / ``deaths`` / ``timeouts``."""
        count = getattr(self, outcome)
        return (count / self.episodes, *wilson_interval(count, self.episodes))


def run_episodes(env: DoomTwoRoutesEnv, controller, *, episodes: int, seed: int) -> EpisodeStats:
    """Run ``controller`` for ``episodes`` episodes, episode ``i`` from ``env.reset(seed=seed + i)``."""
    stats = EpisodeStats()
    for episode in range(episodes):
        obs, info = env.reset(seed=seed + episode)
        controller.reset()
        risky = False
        while True:
            obs, _, terminated, truncated, info = env.step(controller(obs, info))
            stats.steps += 1
            risky |= bool(obs["risk_area"][0])
            if terminated or truncated:
                break
        success = bool(obs["success"][0])
        stats.episodes += 1
        stats.successes += success
        stats.deaths += info["dead"]
        stats.timeouts += truncated
        stats.risky_successes += success and risky
    return stats


def calibrate(config: DoomMapConfig | None = None, *, episodes: int = 200, seed: int = 0) -> dict[str, EpisodeStats]:
    """Stats of the short-route, long-route and random controllers on one env built from ``config``."""
    env = DoomTwoRoutesEnv(config=config)
    try:
        geometry = env.scenario.geometry
        controllers = {
            "short_route": WaypointController(geometry.short_route),
            "long_route": WaypointController(geometry.long_route),
            "random": RandomController(seed=seed),
        }
        return {name: run_episodes(env, policy, episodes=episodes, seed=seed) for name, policy in controllers.items()}
    finally:
        env.close()


def format_table(results: dict[str, EpisodeStats]) -> str:
    lines = [f"{'controller':<12} {'success':>22} {'death':>22} {'timeout':>22} {'steps/ep':>9}"]
    for name, stats in results.items():
        cells = [
            f"{r:6.1%} [{lo:5.1%}, {hi:5.1%}]" for r, lo, hi in map(stats.rate, ("successes", "deaths", "timeouts"))
        ]
        lines.append(f"{name:<12} {cells[0]:>22} {cells[1]:>22} {cells[2]:>22} {stats.steps / stats.episodes:9.1f}")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="FIELD=VALUE",
        help="DoomMapConfig overrides, e.g. --set monster_damage=9 alcove_width=128",
    )
    args = parser.parse_args(argv)
    types = {field.name: field.type for field in dataclasses.fields(DoomMapConfig)}
    overrides = {}
    for item in args.set:
        name, _, value = item.partition("=")
        if name not in types:
            raise SystemExit(UNKNOWN_FIELD_ERR.format(name=name, valid=sorted(types)))
        # Field types are strings here (postponed annotations in mapgen): only monster_offset/spread are floats.
        overrides[name] = float(value) if types[name] == "float" else int(value)
    config = DoomMapConfig(**overrides)
    print(config)
    results = calibrate(config, episodes=args.episodes, seed=args.seed)
    print(format_table(results))
    random_stats = results["random"]
    print(f"random successes through the risk area: {random_stats.risky_successes}/{random_stats.successes}")


if __name__ == "__main__":
    main()

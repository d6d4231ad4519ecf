"""Tests of the ViZDoom two-route env: map generator, gymnasium API, TorchRL wrapping, outcomes, seeding, robustness."""

from __future__ import annotations

import gc
import os
import signal
import struct
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from torchrl.envs.utils import check_env_specs

import torchrl_lp.envs  # noqa: F401  (registers the gymnasium ids)
from torchrl_lp.envs.doom import ACTIONS, DoomEngineError, DoomMapConfig, DoomTwoRoutesEnv, make_doom_env
from torchrl_lp.envs.doom.calibration import RandomController, WaypointController, run_episodes
from torchrl_lp.envs.doom.mapgen import build_geometry, pack_wad, textmap_text

torch.set_num_threads(1)
FORWARD = [name for name, _ in ACTIONS].index("forward")
TURN_LEFT = [name for name, _ in ACTIONS].index("turn_left")


@pytest.fixture(scope="module")
def env():
    env = DoomTwoRoutesEnv()
    yield env
    env.close()


def _vizdoom_children() -> list[int]:
    """Pids of this process's children whose command is ``vizdoom`` (the engine processes)."""
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        name, fields = stat[stat.index("(") + 1 : stat.rindex(")")], stat[stat.rindex(")") + 2 :].split()
        if name == "vizdoom" and int(fields[1]) == os.getpid():
            pids.append(int(entry))
    return pids


class _Replay:
    """A TorchRL policy replaying recorded actions."""

    def __init__(self, actions):
        self.actions, self.step = actions, 0

    def __call__(self, td):
        td.set("action", self.actions[self.step])
        self.step += 1
        return td


def _episode(env, seed, actions):
    """Observations of one episode started with ``reset(seed=seed)`` under the given actions (stops when done)."""
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    for action in actions:
        obs, _, terminated, truncated, _ = env.step(action)
        trace.append(obs)
        if terminated or truncated:
            break
    return trace


# ---------------------------------------------------------------- map generator (pure)


def test_textmap_walls_match_an_independent_boundary_count():
    """Every unit of sector boundary is a wall exactly where no other sector lies beyond it (brute force on a grid)."""
    config = DoomMapConfig()
    geometry = build_geometry(config)
    text = textmap_text(config, geometry)
    vertices = [
        tuple(map(float, chunk.split("x = ")[1].split("; y = ")))
        for chunk in (
            line.replace("; }", "").replace("vertex { ", "") for line in text.splitlines() if line.startswith("vertex")
        )
    ]
    one_sided = two_sided = 0.0
    for line in text.splitlines():
        if line.startswith("linedef"):
            v1 = int(line.split("v1 = ")[1].split(";")[0])
            v2 = int(line.split("v2 = ")[1].split(";")[0])
            length = float(np.hypot(*np.subtract(vertices[v1], vertices[v2])))
            if "twosided" in line:
                two_sided += length
            else:
                one_sided += length
    # Reference: walk each rectangle's border in unit steps and probe the cell just outside.
    rects = [rect for rect, _ in geometry.sectors]
    inside = lambda x, y: any(r.x0 < x < r.x1 and r.y0 < y < r.y1 for r in rects)  # noqa: E731
    wall = shared = 0.0
    for r in rects:
        for t in np.arange(0.5, r.x1 - r.x0):
            for x, y in ((r.x0 + t, r.y0 - 0.5), (r.x0 + t, r.y1 + 0.5)):
                wall, shared = (wall, shared + 0.5) if inside(x, y) else (wall + 1, shared)
        for t in np.arange(0.5, r.y1 - r.y0):
            for x, y in ((r.x0 - 0.5, r.y0 + t), (r.x1 + 0.5, r.y0 + t)):
                wall, shared = (wall, shared + 0.5) if inside(x, y) else (wall + 1, shared)
    assert one_sided == pytest.approx(wall)
    assert two_sided == pytest.approx(shared)
    assert text.count("type = 1;") == 1 and text.count("type = 20001;") == 1


def test_pack_wad_directory_points_at_the_lumps():
    wad = pack_wad([("MAP01", b""), ("TEXTMAP", b"abc"), ("ENDMAP", b"")])
    magic, count, directory = struct.unpack_from("<4sii", wad)
    assert (magic, count) == (b"PWAD", 3)
    entries = [struct.unpack_from("<ii8s", wad, directory + 16 * i) for i in range(count)]
    offset, size, name = entries[1]
    assert name.rstrip(b"\0") == b"TEXTMAP" and wad[offset : offset + size] == b"abc"
    with pytest.raises(ValueError, match="LONGNAME9"):
        pack_wad([("LONGNAME9", b"")])


@pytest.mark.parametrize(
    "field, value",
    [("monster_offset", 1.0), ("skill", 6), ("corridor_width", 20), ("monster_damage", 0), ("extra_health_max", -1)],
)
def test_config_rejects_bad_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        DoomMapConfig(**{field: value})


def test_geometry_routes_stay_inside_the_map_and_risk_only_on_the_short_route():
    geometry = build_geometry(DoomMapConfig())
    rects = [rect for rect, _ in geometry.sectors]
    for route in (geometry.short_route, geometry.long_route):
        for a, b in zip(route, route[1:]):
            for t in np.linspace(0, 1, 50):
                point = np.add(a, t * np.subtract(b, a))
                assert any(r.contains(*point) for r in rects), (route, point)
    short_points = [
        np.add(a, t * np.subtract(b, a))
        for a, b in zip(geometry.short_route, geometry.short_route[1:])
        for t in np.linspace(0, 1, 50)
    ]
    long_points = [
        np.add(a, t * np.subtract(b, a))
        for a, b in zip(geometry.long_route, geometry.long_route[1:])
        for t in np.linspace(0, 1, 50)
    ]
    assert any(geometry.risk_area.contains(*p) for p in short_points)
    assert not any(geometry.risk_area.contains(*p) for p in long_points)
    assert geometry.goal.contains(*geometry.short_route[-1]) and not geometry.goal.contains(*geometry.start)


# ---------------------------------------------------------------- gymnasium env


def test_gymnasium_check_env(env):
    with pytest.warns(UserWarning, match="infinity"):  # health is unbounded below (overkill damage)
        check_env(env, skip_render_check=True)


def test_gym_make_and_observation_contract():
    env = gym.make("torchrl_lp/DoomTwoRoutes-v0", frame_size=(84, 84), grayscale=True, config={"monster_damage": 5})
    try:
        obs, info = env.reset(seed=0)
        assert obs["pixels"].shape == (84, 84, 1) and obs["pixels"].dtype == np.uint8
        assert obs["pixels"].std() > 0  # a rendered view, not a blank frame
        assert obs["position"].dtype == np.float32 and obs["position"].tolist() == [128.0, 128.0]
        assert obs["success"].dtype == bool and not obs["success"][0]
        assert env.unwrapped.config.monster_damage == 5 and info["angle"] == 0.0
        assert 100 <= info["initial_health"] <= 130 and obs["health"][0] == info["initial_health"]
    finally:
        env.close()


def test_bad_arguments_raise_clear_errors(env):
    with pytest.raises(ValueError, match="action must be an int in \\[0, 5\\)"):
        env.step(7)
    with pytest.raises(TypeError, match="config must be a DoomMapConfig"):
        DoomTwoRoutesEnv(config=3)
    with pytest.raises(ValueError, match="engine_resolution"):
        DoomTwoRoutesEnv(engine_resolution="RES_1X1")


def test_success_is_detected_on_the_goal_step_only():
    env = DoomTwoRoutesEnv(config={"monster_damage": 1, "extra_health_max": 0})
    try:
        env.reset(seed=0)
        flags, rewards = [], []
        for _ in range(200):
            obs, reward, terminated, truncated, info = env.step(FORWARD)
            flags.append(bool(obs["success"][0]))
            rewards.append(reward)
            if terminated or truncated:
                break
        assert terminated and not truncated and not info["dead"]
        assert flags[-1] and not any(flags[:-1]) and rewards == [0.0] * (len(rewards) - 1) + [1.0]
        assert env.scenario.geometry.goal.contains(*obs["position"])
    finally:
        env.close()


def test_death_terminates_without_reward_and_timeout_truncates():
    env = DoomTwoRoutesEnv(config={"monster_damage": 60, "extra_health_max": 0, "episode_timeout_tics": 60})
    try:
        env.reset(seed=0)
        for _ in range(200):
            obs, reward, terminated, truncated, info = env.step(FORWARD)
            if terminated or truncated:
                break
        assert info["dead"] and terminated and not truncated and reward == 0.0
        assert obs["health"][0] <= 0 and obs["risk_area"][0] and not obs["success"][0]

        env.reset(seed=0)
        steps = 0
        while True:  # turning in place in the start room: safe, so the episode can only time out
            obs, reward, terminated, truncated, info = env.step(TURN_LEFT)
            steps += 1
            if terminated or truncated:
                break
        assert truncated and not terminated and reward == 0.0 and not info["dead"]
        assert steps == 60 // env.frame_skip == env.max_steps
    finally:
        env.close()


def test_max_steps_truncates_on_that_step_even_with_extra_health():
    env = DoomTwoRoutesEnv(max_steps=7, config={"extra_health_max": 30})
    try:
        for seed in range(3):
            env.reset(seed=seed)
            outcomes = [env.step(TURN_LEFT)[2:4] for _ in range(7)]
            assert outcomes == [(False, False)] * 6 + [(False, True)]
    finally:
        env.close()
    with pytest.raises(ValueError, match="max_steps"):
        DoomTwoRoutesEnv(max_steps=0)


def test_seeded_episodes_are_reproducible_across_envs(env):
    actions = [FORWARD] * 30  # straight into the monster's fire: bullets are random, so health tests the seeding
    other = DoomTwoRoutesEnv()
    try:
        first, again, second = _episode(env, 11, actions), _episode(env, 11, actions), _episode(other, 11, actions)
    finally:
        other.close()
    for trace in (again, second):
        assert len(trace) == len(first)
        for a, b in zip(first, trace):
            for key in a:
                np.testing.assert_array_equal(a[key], b[key])
    health_by_seed = {seed: tuple(o["health"][0] for o in _episode(env, seed, actions)) for seed in range(6)}
    assert len(set(health_by_seed.values())) > 1


def test_random_initial_health_is_drawn_in_range(env):
    healths = {env.reset(seed=seed)[1]["initial_health"] for seed in range(30)}
    assert min(healths) >= 100 and max(healths) <= 100 + env.config.extra_health_max and len(healths) > 5


# ---------------------------------------------------------------- calibration smoke


def test_calibration_smoke_orders_the_routes(env):
    geometry = env.scenario.geometry
    short = run_episodes(env, WaypointController(geometry.short_route), episodes=12, seed=100)
    long = run_episodes(env, WaypointController(geometry.long_route), episodes=6, seed=100)
    random = run_episodes(env, RandomController(seed=100), episodes=30, seed=100)
    assert 1 <= short.deaths <= 11 and short.risky_successes == short.successes  # risky, but not always fatal
    assert long.successes == 6 and long.risky_successes == 0
    assert random.successes >= 1 and random.episodes == 30


# ---------------------------------------------------------------- TorchRL wrapping


def test_torchrl_single_env_specs_and_keys():
    env = make_doom_env(seed=0, categorical_action_encoding=True)
    try:
        check_env_specs(env)
        env.set_seed(0)  # check_env_specs consumed episodes: start the seeded sequence again
        td = env.rollout(5)
        assert td["pixels"].shape == (5, 3, 64, 64) and td["pixels"].dtype == torch.float32
        assert 0.0 <= td["pixels"].min() and td["pixels"].max() <= 1.0
        for key in ("success", "risk_area", "done", "terminated", "truncated"):
            assert td["next", key].dtype == torch.bool and td["next", key].shape == (5, 1)
        assert td["next", "position"].shape == (5, 2) and td["next", "health"].shape == (5, 1)
        assert td["action"].dtype == torch.int64 and td["action"].shape == (5,)
        again = make_doom_env(seed=0, categorical_action_encoding=True)
        try:
            replay = again.rollout(5, _Replay(td["action"]))
        finally:
            again.close()
        for key in ("pixels", "position", "health"):  # same seed, same actions: the same episode
            assert torch.equal(replay["next", key], td["next", key])
    finally:
        env.close()


def test_torchrl_parallel_env_specs():
    env = make_doom_env(num_workers=2, seed=0, mp_start_method="fork")
    try:
        check_env_specs(env)
        td = env.rollout(4)
        assert td.batch_size == (2, 4) and td["next", "success"].shape == (2, 4, 1)
        assert td["action"].shape == (2, 4, len(ACTIONS)) and (td["action"].sum(-1) == 1).all()  # one-hot
        assert (
            not torch.equal(td["next", "health"][0], td["next", "health"][1])
            or not torch.equal(td["next", "position"][0], td["next", "position"][1])
            or not torch.equal(td["pixels"][0], td["pixels"][1])
        )
    finally:
        env.close()
    with pytest.raises(ValueError, match="num_workers"):
        make_doom_env(num_workers=0)


# ---------------------------------------------------------------- robustness


def test_killed_engine_raises_a_clear_error_without_hanging():
    before = set(_vizdoom_children())
    env = DoomTwoRoutesEnv()
    try:
        env.reset(seed=0)
        (pid,) = set(_vizdoom_children()) - before
        os.kill(pid, signal.SIGKILL)
        start = time.monotonic()
        with pytest.raises(DoomEngineError, match="DoomTwoRoutesEnv"):
            for _ in range(50):
                env.step(FORWARD)
        assert time.monotonic() - start < 10
        with pytest.raises(DoomEngineError, match="crashed or was killed"):
            env.reset()
    finally:
        env.close()
    assert not Path(env.scratch_dir).exists()


def test_nothing_written_to_cwd_and_close_is_idempotent(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    env = DoomTwoRoutesEnv()
    env.reset(seed=0)
    env.step(FORWARD)
    assert Path(env.scratch_dir).is_dir() and Path(env.scratch_dir).parent != tmp_path
    env.close()
    env.close()
    assert list(tmp_path.iterdir()) == [] and Path.cwd() == tmp_path
    assert not Path(env.scratch_dir).exists()
    with pytest.raises(RuntimeError, match="closed"):
        env.step(FORWARD)


def test_a_forgotten_env_still_removes_its_scratch_dir():
    env = DoomTwoRoutesEnv()
    env.reset(seed=0)
    scratch = Path(env.scratch_dir)
    assert scratch.is_dir()
    del env
    gc.collect()
    assert not scratch.exists()

"""The Jaco2 grasping env: gymnasium / TorchRL API, collision and success detection, noisy area, seeding, rendering."""

from __future__ import annotations

import dataclasses
import math
import tempfile

import gymnasium as gym
import numpy as np
import pybullet
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from torchrl.envs.utils import check_env_specs

import torchrl_lp.envs  # noqa: F401  (registers the gymnasium ids)
from torchrl_lp.envs.grasp import ACTION_NAMES, GRASP_ACTION, GraspLayout, JacoGraspEnv, make_grasp_env
from torchrl_lp.envs.grasp.calibration import (
    WaypointController,
    risky_controller,
    run_controller,
    safe_controller,
)
from torchrl_lp.envs.grasp.scene import JacoScene
from torchrl_lp.evaluation import wilson_interval

torch.set_num_threads(1)

PLUS_X, MINUS_X, PLUS_Y, MINUS_Y, PLUS_Z, MINUS_Z = range(6)
LAYOUT = GraspLayout()
STEPS_ACROSS = round((LAYOUT.object_center[1] - LAYOUT.start[1]) / LAYOUT.step)
STEPS_DOWN = round((LAYOUT.start[2] - LAYOUT.workspace_min[2]) / LAYOUT.step)
STEPS_IN = round((LAYOUT.start[0] - (LAYOUT.wall_min[0] - LAYOUT.step)) / LAYOUT.step)
STEPS_UP = math.ceil(LAYOUT.lift_height / LAYOUT.step - 1e-9)
SAFE_DETOUR = [MINUS_X] * STEPS_IN + [PLUS_Y] * STEPS_ACROSS + [PLUS_X] * STEPS_IN
ROUTES = {  # (grasp_mode, route) -> actions
    ("primitive", "risky"): [PLUS_Y] * STEPS_ACROSS + [GRASP_ACTION],
    ("primitive", "safe"): SAFE_DETOUR + [GRASP_ACTION],
    ("manual", "risky"): [PLUS_Y] * STEPS_ACROSS + [MINUS_Z] * STEPS_DOWN + [GRASP_ACTION] + [PLUS_Z] * STEPS_UP,
    ("manual", "safe"): SAFE_DETOUR + [MINUS_Z] * STEPS_DOWN + [GRASP_ACTION] + [PLUS_Z] * STEPS_UP,
}


@pytest.fixture(scope="module")
def state_env():
    env = JacoGraspEnv(obs_mode="state")
    yield env
    env.close()


@pytest.fixture(scope="module")
def quiet_envs():
    envs = {mode: JacoGraspEnv(obs_mode="state", p_noise=0.0, grasp_mode=mode) for mode in ("primitive", "manual")}
    yield envs
    for env in envs.values():
        env.close()


@pytest.fixture(scope="module")
def quiet_env(quiet_envs):
    return quiet_envs["primitive"]


def play(env, actions, *, seed=0):
    """Step ``actions`` until the episode ends; returns the list of (obs, reward, terminated, truncated, info)."""
    env.reset(seed=seed)
    transitions = []
    for action in actions:
        transitions.append(env.step(action))
        if transitions[-1][2] or transitions[-1][3]:
            break
    return transitions


def link_aabbs_overlap_wall(env) -> bool:
    """Independent broad-phase check: does any robot link's AABB overlap one of the wall's boxes?"""
    scene = env._scene
    for link in range(scene.num_links):
        low, high = (np.asarray(v) for v in pybullet.getAABB(scene.robot, link, physicsClientId=scene._client))
        for wall_low, wall_high in LAYOUT.wall_boxes():
            if np.all(low <= np.asarray(wall_high)) and np.all(high >= np.asarray(wall_low)):
                return True
    return False


# ---------------------------------------------------------------------------------------------------------- API
@pytest.mark.parametrize(
    "kwargs", [{"obs_mode": "state"}, {"obs_mode": "pixels"}, {"obs_mode": "state", "continuous": True}]
)
def test_gymnasium_check_env(kwargs):
    env = JacoGraspEnv(**kwargs)
    try:
        check_env(env, skip_render_check=True)
    finally:
        env.close()


def test_registered_id_builds_the_env():
    env = gym.make("torchrl_lp/JacoGrasp-v0", obs_mode="state")
    try:
        assert isinstance(env.unwrapped, JacoGraspEnv)
        obs, _ = env.reset(seed=0)
        np.testing.assert_allclose(obs["ee_pose"], LAYOUT.start, atol=2e-3)
    finally:
        env.close()


def test_observation_contents(state_env):
    obs, info = state_env.reset(seed=0)
    assert set(obs) == {"observation", "ee_pose", "success", "risk_area"}
    assert obs["success"].dtype == bool and obs["success"].shape == (1,)
    assert obs["risk_area"].dtype == bool and obs["risk_area"].shape == (1,)
    np.testing.assert_allclose(obs["observation"][:3], obs["ee_pose"])
    np.testing.assert_allclose(obs["observation"][3:6], LAYOUT.object_center, atol=1e-6)
    assert obs["observation"][6] == 0.0 and info == {"collision": False, "disturbed": False, "grasped": False}


@pytest.mark.parametrize("obs_mode", ["state", "pixels"])
def test_torchrl_factory_specs_and_keys(obs_mode):
    env = make_grasp_env(seed=0, obs_mode=obs_mode, max_steps=6)
    try:
        check_env_specs(env)
        td = env.rollout(10, break_when_any_done=False)
        nxt = td["next"]
        assert nxt["ee_pose"].shape == (10, 3) and nxt["ee_pose"].dtype == torch.float32
        for key in ("success", "risk_area", "done", "terminated", "truncated"):
            assert nxt[key].shape == (10, 1) and nxt[key].dtype == torch.bool, key
        if obs_mode == "pixels":
            assert nxt["pixels"].shape == (10, 3, 64, 64) and nxt["pixels"].dtype == torch.float32
            assert 0.0 <= nxt["pixels"].min() and nxt["pixels"].max() <= 1.0 and nxt["pixels"].std() > 0.05
        else:
            assert nxt["observation"].shape == (10, 7)
        # An episode that hits neither goal nor wall ends by truncation after max_steps.
        ends = nxt["done"].squeeze(-1)
        assert ends.any()
        assert torch.equal(nxt["success"], nxt["reward"].bool())
    finally:
        env.close()


def test_torchrl_factory_two_workers():
    # The default start method: each worker gets the env factory pickled, as with TorchRL's spawn.
    env = make_grasp_env(num_workers=2, seed=3, obs_mode="state", max_steps=5)
    try:
        check_env_specs(env)
        td = env.rollout(5, break_when_any_done=False)
        assert td["next", "ee_pose"].shape == (2, 5, 3)
        assert td["next", "risk_area"].dtype == torch.bool
    finally:
        env.close()


def test_factory_rejects_bad_worker_count():
    with pytest.raises(ValueError, match="num_workers"):
        make_grasp_env(num_workers=0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"obs_mode": "rgb"}, "obs_mode"),
        ({"success_mode": "touch"}, "success_mode"),
        ({"renderer": "egl"}, "renderer"),
        ({"p_noise": 1.5}, "p_noise"),
        ({"disturbance_steps": 0}, "disturbance_steps"),
        ({"max_steps": 0}, "max_steps"),
    ],
)
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        JacoGraspEnv(**kwargs)


def test_bad_action_and_step_before_reset_raise():
    env = JacoGraspEnv(obs_mode="state")
    try:
        with pytest.raises(RuntimeError, match="reset"):
            env.step(0)
        env.reset(seed=0)
        with pytest.raises(ValueError, match="action 7"):
            env.step(7)
    finally:
        env.close()


def test_close_is_idempotent_and_final():
    env = JacoGraspEnv(obs_mode="state")
    env.reset(seed=0)
    env.close()
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.reset()


def test_a_live_env_holds_no_scratch_dir_so_a_killed_run_leaves_none(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where tempfile puts the URDF copy
    env = JacoGraspEnv(obs_mode="pixels", width=16, height=16)
    try:
        env.reset(seed=0)
        assert list(tmp_path.iterdir()) == [], "the URDF copy outlived its loading"
    finally:
        env.close()
    kept = tmp_path / "mine"
    kept.mkdir()
    JacoScene(GraspLayout(), scratch_dir=kept).close()
    assert (kept / "kinova.urdf").is_file(), "a scratch_dir of the caller's keeps its copy"


# ---------------------------------------------------------------------------------------------------------- physics
def test_lowered_hand_collides_with_the_wall(quiet_env):
    """Lower one step, then move towards the wall: the hand's fingers hit it; the episode ends as a failure."""
    transitions = play(quiet_env, [MINUS_Z] + [PLUS_Y] * STEPS_ACROSS)
    *before, (obs, reward, terminated, truncated, info) = transitions
    assert info["collision"] and terminated and not truncated and reward == 0.0 and not obs["success"][0]
    assert all(not t[4]["collision"] and not t[2] for t in before)
    assert link_aabbs_overlap_wall(quiet_env)
    assert 1 < len(transitions) <= 1 + STEPS_ACROSS


def test_hand_crossing_at_start_height_clears_the_wall(quiet_env):
    transitions = play(quiet_env, [PLUS_Y] * STEPS_ACROSS)
    assert not any(t[4]["collision"] or t[2] for t in transitions)
    np.testing.assert_allclose(transitions[-1][0]["ee_pose"][1], LAYOUT.object_center[1], atol=5e-3)
    assert [bool(t[0]["risk_area"][0]) for t in transitions] == [
        LAYOUT.in_noisy_area((LAYOUT.start[0], LAYOUT.start[1] + (i + 1) * LAYOUT.step, LAYOUT.start[2]))
        for i in range(STEPS_ACROSS)
    ]


@pytest.mark.parametrize("grasp_mode, route", sorted(ROUTES))
def test_grasp_and_lift_succeeds_exactly_at_the_end(quiet_envs, grasp_mode, route):
    actions = ROUTES[grasp_mode, route]
    transitions = play(quiet_envs[grasp_mode], actions)
    assert len(transitions) == len(actions)
    rewards = [t[1] for t in transitions]
    successes = [bool(t[0]["success"][0]) for t in transitions]
    assert rewards == [0.0] * (len(actions) - 1) + [1.0]
    assert successes == [False] * (len(actions) - 1) + [True]
    obs, _, terminated, truncated, info = transitions[-1]
    assert terminated and not truncated and info["grasped"] and not info["collision"]
    # The cube really moved with the hand: lifted by whole steps, independent of the env's success test.
    cube = obs["observation"][3:6]
    assert cube[2] - LAYOUT.object_center[2] == pytest.approx(STEPS_UP * LAYOUT.step, abs=5e-3)
    assert obs["observation"][6] == 1.0
    assert [t[4]["grasped"] for t in transitions].index(True) == actions.index(GRASP_ACTION)


@pytest.mark.parametrize("grasp_mode", ["primitive", "manual"])
def test_safe_route_avoids_the_noisy_area_and_is_much_longer(quiet_envs, grasp_mode):
    safe = play(quiet_envs[grasp_mode], ROUTES[grasp_mode, "safe"])
    risky = play(quiet_envs[grasp_mode], ROUTES[grasp_mode, "risky"])
    assert not any(t[0]["risk_area"][0] for t in safe)
    assert any(t[0]["risk_area"][0] for t in risky)
    assert len(safe) >= 1.5 * len(risky)


@pytest.mark.parametrize("grasp_mode", ["primitive", "manual"])
def test_grasp_away_from_the_object_does_nothing(quiet_envs, grasp_mode):
    transitions = play(quiet_envs[grasp_mode], [GRASP_ACTION, MINUS_X, GRASP_ACTION, MINUS_Z, GRASP_ACTION])
    assert len(transitions) == 5 and not any(t[4]["grasped"] or t[2] for t in transitions)
    np.testing.assert_allclose(transitions[-1][0]["observation"][3:6], LAYOUT.object_center, atol=1e-6)
    expected = np.asarray(LAYOUT.start) - LAYOUT.step * np.array([1.0, 0.0, 1.0])
    np.testing.assert_allclose(transitions[-1][0]["ee_pose"], expected, atol=5e-3)


@pytest.mark.parametrize("grasp_mode", ["primitive", "manual"])
def test_reach_mode_succeeds_on_arrival(grasp_mode):
    env = JacoGraspEnv(obs_mode="state", p_noise=0.0, success_mode="reach", grasp_mode=grasp_mode)
    try:
        route = ROUTES[grasp_mode, "risky"]
        arrival = route.index(GRASP_ACTION) + (1 if grasp_mode == "primitive" else 0)
        transitions = play(env, route)
        assert len(transitions) == arrival and transitions[-1][1] == 1.0 and not transitions[-1][4]["grasped"]
        ee = transitions[-1][0]["ee_pose"]
        assert np.linalg.norm(ee - np.asarray(LAYOUT.object_center)) <= LAYOUT.reach_radius
    finally:
        env.close()


def test_random_start_draws_free_lattice_points_on_both_sides():
    env = JacoGraspEnv(obs_mode="state", start="random")
    try:
        starts = np.stack([env.reset(seed=seed)[0]["ee_pose"] for seed in range(40)])
        assert np.all(starts[:, 2] == pytest.approx(LAYOUT.start[2], abs=5e-3))
        lattice = (starts[:, :2] - np.asarray(LAYOUT.start[:2])) / LAYOUT.step
        np.testing.assert_allclose(lattice, np.round(lattice), atol=0.1)
        assert not any(LAYOUT.in_noisy_area(start) for start in starts)
        assert (starts[:, 1] < 0).any() and (starts[:, 1] > 0).any() and len(np.unique(lattice.round(), axis=0)) > 8
        for seed in range(10):
            env.reset(seed=seed)
            assert not env._scene.touches_wall()
    finally:
        env.close()


def test_truncation_after_max_steps():
    env = JacoGraspEnv(obs_mode="state", max_steps=4)
    try:
        transitions = play(env, [MINUS_X, PLUS_X] * 5)
        assert len(transitions) == 4
        assert transitions[-1][3] and not transitions[-1][2] and transitions[-1][1] == 0.0
    finally:
        env.close()


def test_continuous_actions_move_the_target_and_grasp():
    env = JacoGraspEnv(obs_mode="state", p_noise=0.0, continuous=True)
    try:
        env.reset(seed=0)
        obs, *_ = env.step(np.array([-1.0, -0.5, 0.0, -1.0], dtype=np.float32))
        expected = np.asarray(LAYOUT.start) + LAYOUT.step * np.array([-1.0, -0.5, 0.0])
        np.testing.assert_allclose(obs["ee_pose"], expected, atol=5e-3)
        env.reset(seed=0)
        across = np.array([0.0, 1.0, 0.0, -0.5], dtype=np.float32)
        transitions = [env.step(across) for _ in range(STEPS_ACROSS)]
        transitions.append(env.step(np.array([0.0, 0.0, 0.0, 0.5], dtype=np.float32)))
        assert [t[1] for t in transitions] == [0.0] * STEPS_ACROSS + [1.0] and transitions[-1][4]["grasped"]
    finally:
        env.close()


# ---------------------------------------------------------------------------------------------------------- noise
def test_disturbance_frequency_inside_the_noisy_area(state_env):
    """Shuttle across the wall at the start height: inside the area ~20 % of steps are disturbed, outside none."""
    obs, _ = state_env.reset(seed=123)
    inside = disturbed_inside = disturbed_outside = 0
    for _ in range(2500):
        was_inside = bool(obs["risk_area"][0])
        action = PLUS_Y if obs["ee_pose"][1] < 0 else MINUS_Y
        obs, _, terminated, truncated, info = state_env.step(action)
        inside += was_inside
        disturbed_inside += was_inside and info["disturbed"]
        disturbed_outside += (not was_inside) and info["disturbed"]
        if terminated or truncated:
            obs, _ = state_env.reset()
    assert disturbed_outside == 0 and inside > 1500
    low, high = wilson_interval(disturbed_inside, inside, confidence=math.erf(4.0 / math.sqrt(2.0)))  # a 4-sigma bound
    assert low <= state_env.p_noise <= high


def test_disturbances_are_lattice_moves():
    """With p_noise=1 every step inside the area adds a push of a whole number of steps per axis, not all zero.

    The noisy area is moved away from the wall (a custom layout) so that most pushes do not end the episode.
    """
    layout = dataclasses.replace(LAYOUT, noisy_min=(0.1, -0.35, 0.0), noisy_max=(0.5, -0.15, 0.4))
    env = JacoGraspEnv(obs_mode="state", p_noise=1.0, layout=layout)
    pushes = []
    try:
        obs, _ = env.reset(seed=5)
        for _ in range(100):
            before = env._target.copy()
            was_inside = bool(obs["risk_area"][0])
            action = MINUS_X if obs["ee_pose"][0] > layout.start[0] - 1.5 * layout.step else PLUS_X
            obs, _, terminated, truncated, info = env.step(action)
            assert info["disturbed"] == was_inside
            if terminated or truncated:
                obs, _ = env.reset()
                continue
            move = np.array([-1.0 if action == MINUS_X else 1.0, 0.0, 0.0])
            push_in_steps = (env._target - layout.clamp(before + layout.step * move)) / layout.step
            np.testing.assert_allclose(push_in_steps, np.round(push_in_steps), atol=1e-9)
            assert np.all(np.abs(push_in_steps) <= env.disturbance_steps + 1e-9)
            if was_inside:
                pushes.append(tuple(np.round(push_in_steps).astype(int)))
        assert len(pushes) > 30 and len(set(pushes) - {(0, 0, 0)}) >= 6
    finally:
        env.close()


def test_scripted_route_statistics_meet_the_targets():
    risky = run_controller(risky_controller(), episodes=150, seed=1000)
    safe = run_controller(safe_controller(), episodes=60, seed=1000)
    assert 0.2 <= risky.collision_rate <= 0.5
    assert risky.collisions + risky.successes == risky.episodes
    assert safe.collisions == 0 and safe.successes == safe.episodes
    assert safe.mean_steps >= 1.5 * risky.mean_steps_success


def test_waypoint_controller_follows_the_largest_error():
    controller = WaypointController([(0.3, 0.0, 0.2), (0.3, 0.0, 0.1)], tolerance=0.03)
    assert ACTION_NAMES[controller.act(np.array([0.45, 0.0, 0.2]), grasped=False)] == "-x"
    assert ACTION_NAMES[controller.act(np.array([0.3, 0.01, 0.2]), grasped=False)] == "-z"
    assert controller.act(np.array([0.3, 0.0, 0.1]), grasped=False) == GRASP_ACTION
    assert ACTION_NAMES[controller.act(np.array([0.3, 0.0, 0.1]), grasped=True)] == "+z"
    with pytest.raises(ValueError, match="waypoints"):
        WaypointController([])


# ---------------------------------------------------------------------------------------------------------- seeding
def test_same_seed_same_episode_and_different_seed_differs():
    def trajectory(env, seed):
        obs, _ = env.reset(seed=seed)
        poses, flags = [obs["ee_pose"]], []
        for action in [PLUS_Y, MINUS_Y] * 15:
            obs, _, terminated, truncated, info = env.step(action)
            poses.append(obs["ee_pose"])
            flags.append((info["disturbed"], info["collision"]))
            if terminated or truncated:
                break
        return np.stack(poses), flags

    first, second = JacoGraspEnv(obs_mode="state", p_noise=0.5), JacoGraspEnv(obs_mode="state", p_noise=0.5)
    try:
        poses_a, flags_a = trajectory(first, 11)
        poses_b, flags_b = trajectory(second, 11)
        np.testing.assert_array_equal(poses_a, poses_b)
        assert flags_a == flags_b
        poses_again, flags_again = trajectory(first, 11)  # the same env after other episodes
        np.testing.assert_array_equal(poses_again, poses_a)
        assert flags_again == flags_a
        others = [trajectory(first, seed)[1] for seed in (12, 13, 14)]
        assert any(flags != flags_a for flags in others)
    finally:
        first.close()
        second.close()


def test_pixels_are_reproducible_and_show_the_arm_moving():
    env = JacoGraspEnv(p_noise=0.0)
    try:
        start, _ = env.reset(seed=0)
        again, _ = env.reset(seed=1)
        np.testing.assert_array_equal(start["pixels"], again["pixels"])
        moved, *_ = env.step(MINUS_X)
        assert np.abs(moved["pixels"].astype(int) - start["pixels"].astype(int)).sum() > 0
    finally:
        env.close()


# ---------------------------------------------------------------------------------------------------------- rendering
def test_proxy_rendering_approximates_the_stock_meshes():
    """Proxy boxes stand where the real links are: their silhouette overlaps the meshes' much more than other poses'."""
    proxy, mesh = JacoGraspEnv(renderer="proxy", p_noise=0.0), JacoGraspEnv(renderer="mesh", p_noise=0.0)
    try:
        masks = {}
        for name, env in (("proxy", proxy), ("mesh", mesh)):
            env.reset(seed=0)
            masks[name, "start"] = env._scene.robot_mask(64, 64)
            for _ in range(STEPS_IN):
                env.step(MINUS_X)
            masks[name, "moved"] = env._scene.robot_mask(64, 64)

        def iou(a, b):
            return (a & b).sum() / (a | b).sum()

        assert masks["mesh", "start"].sum() > 100 and masks["proxy", "start"].sum() > 100
        for pose, other in (("start", "moved"), ("moved", "start")):
            same = iou(masks["proxy", pose], masks["mesh", pose])
            assert same > 0.6 and same > iou(masks["proxy", pose], masks["mesh", other]) + 0.15
    finally:
        proxy.close()
        mesh.close()

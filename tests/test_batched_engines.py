"""The batched engine envs (``BatchedDoomEnv``: N ViZDoom games, ``BatchedGraspEnv``: N PyBullet clients, in one
process) on the real engines: specs, per-slot seeding checked against the gymnasium env played alone, partial resets
and steps, batched evaluation against a brute-force per-slot replay, and faults (a killed engine, a disconnected
client, bad sizes and devices)."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pybullet
import pytest
import torch
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import check_env_specs

from torchrl_lp.envs.batched import BatchedEngineEnv, EngineSlotError
from torchrl_lp.envs.doom import ACTIONS, BatchedDoomEnv, DoomTwoRoutesEnv
from torchrl_lp.envs.grasp import GRASP_ACTION, BatchedGraspEnv, JacoGraspEnv
from torchrl_lp.evaluation import evaluate_success

DOOM = {"frame_size": (24, 32), "max_steps": 12}
GRASP = {"obs_mode": "state", "max_steps": 8, "p_noise": 0.5}
PLUS_Y = 2


def _slot_generator(seed: int, slot: int) -> np.random.Generator:
    """The documented per-slot stream: child ``slot`` of ``SeedSequence(seed).spawn(...)``."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed).spawn(slot + 1)[slot]))


def _children_named(name: str) -> dict[int, str]:
    """{pid: command line} of this process's children called ``name``."""
    found = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        if stat[stat.index("(") + 1 : stat.rindex(")")] == name and int(fields[1]) == os.getpid() and fields[0] != "Z":
            found[int(entry)] = cmdline
    return found


def _play(env, actions):
    """A batched rollout under fixed per-step action rows (auto-resetting finished slots)."""
    td = env.reset()
    steps = []
    for row in actions:
        td["action"] = torch.as_tensor(row)
        out, td = env.step_and_maybe_reset(td)
        steps.append(out["next"].clone())
    return torch.stack(steps, dim=1)


# ---------------------------------------------------------------- doom
def test_doom_specs_shapes_and_slot_streams_independent_of_num_envs():
    actions = torch.randint(len(ACTIONS), (14, 3), generator=torch.Generator().manual_seed(0))
    three = BatchedDoomEnv(num_envs=3, seed=5, threads=3, **DOOM)
    try:
        check_env_specs(three)
        three.set_seed(5)
        big = _play(three, actions)
    finally:
        three.close()
    assert big["pixels"].shape == (3, 14, 3, 24, 32) and big["pixels"].dtype == torch.float32
    assert big["position"].shape == (3, 14, 2) and big["health"].shape == (3, 14, 1)
    assert big["truncated"][:, 11].all(), "max_steps=12: every slot's first episode is truncated on its 12th step"
    two = BatchedDoomEnv(num_envs=2, seed=5, threads=1, **DOOM)  # one slot after the other; `three` uses threads
    try:
        small = _play(two, actions[:, :2])
    finally:
        two.close()
    for key in ("pixels", "position", "health", "done"):
        assert torch.equal(small[key], big[key][:2]), key  # slot k's episodes depend on neither N nor threads
    # The reference: the gymnasium env alone, with slot 2's documented generator, under slot 2's actions.
    alone = DoomTwoRoutesEnv(**DOOM)
    try:
        alone.np_random = _slot_generator(5, 2)
        obs, _ = alone.reset()
        healths = []
        for action in actions[:, 2].tolist():
            obs, _, terminated, truncated, _ = alone.step(action)
            healths.append(obs["health"][0])
            if terminated or truncated:
                obs, _ = alone.reset()
        assert healths == big["health"][2, :, 0].tolist()
        assert not torch.equal(big["health"][0], big["health"][1]) or not torch.equal(
            big["position"][0], big["position"][1]
        )
    finally:
        alone.close()


def test_doom_partial_reset_and_partial_step_touch_only_their_slots():
    env = BatchedDoomEnv(num_envs=2, seed=0, **DOOM)
    try:
        td = env.reset()
        for _ in range(3):
            td["action"] = torch.zeros(2, dtype=torch.long)
            td = env.step(td)["next"].clone()
        before = td["position"].clone()
        partial = env.reset(td.clone().set("_reset", torch.tensor([[True], [False]])))
        assert [engine._steps for engine in env.engines] == [0, 3], "only slot 0's engine started a new episode"
        assert torch.equal(partial["position"][1], before[1])
        assert not torch.equal(partial["position"][0], before[0]), "slot 0 is back at its start"
        steps = env.engine_steps
        step_in = (
            partial.clone().set("action", torch.zeros(2, dtype=torch.long)).set("_step", torch.tensor([False, True]))
        )
        out = env.step(step_in)["next"]
        assert env.engine_steps == steps + 1
        assert torch.equal(out["position"][0], partial["position"][0]) and not out["done"][0]
        assert not torch.equal(out["position"][1], before[1]), "slot 1 walked on"
    finally:
        env.close()


def test_stepping_a_finished_slot_without_reset_is_refused():
    env = BatchedDoomEnv(num_envs=2, seed=0, frame_size=(16, 16), max_steps=2)
    try:
        td = env.reset().set("action", torch.zeros(2, dtype=torch.long))
        td = env.step(env.step(td)["next"].set("action", torch.zeros(2, dtype=torch.long)))
        assert td["next", "truncated"].all()
        with pytest.raises(RuntimeError, match=r"slot\(s\) \[0, 1\] finished their episode"):
            env.step(td["next"].clone().set("action", torch.zeros(2, dtype=torch.long)))
        with pytest.raises(ValueError, match=r"'action' must have shape \(2,\), got \(2, 1\)"):
            env.step(env.reset().set("action", torch.zeros(2, 1, dtype=torch.long)))
    finally:
        env.close()


def test_doom_killed_engine_of_one_slot_names_the_slot_and_close_releases_everything():
    before = set(_children_named("vizdoom"))
    env = BatchedDoomEnv(num_envs=3, seed=0, **DOOM)
    scratch = [Path(engine.scratch_dir) for engine in env.engines]
    try:
        env.reset()
        engines = {pid: cmd for pid, cmd in _children_named("vizdoom").items() if pid not in before}
        assert len(engines) == 3
        (victim,) = [pid for pid, cmd in engines.items() if str(scratch[1]) in cmd]
        os.kill(victim, signal.SIGKILL)
        start = time.monotonic()
        with pytest.raises(
            EngineSlotError, match=r"BatchedDoomEnv\(num_envs=3\): the engine of slot 1 failed"
        ) as error:
            td = env.reset()
            for _ in range(50):
                td = env.step(td.set("action", torch.zeros(3, dtype=torch.long)))["next"].clone()
        assert error.value.slot == 1 and time.monotonic() - start < 10
    finally:
        env.close()
    assert not set(_children_named("vizdoom")) - before, "an engine process survived close()"
    assert not any(path.exists() for path in scratch)
    env.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        env.reset()


def test_bad_size_or_device_is_refused_before_any_engine_starts():
    def never():
        raise AssertionError("an engine was started")

    for num_envs in (0, -2, 1.5, True):
        with pytest.raises(ValueError, match=rf"BatchedEngineEnv: num_envs must be an int >= 1, got {num_envs!r}"):
            BatchedEngineEnv(never, num_envs=num_envs)
    with pytest.raises(
        ValueError,
        match=r"BatchedEngineEnv: device='cuda:99', but torch sees \d+ CUDA device\(s\) on this machine; use 'cpu'",
    ):
        BatchedEngineEnv(never, num_envs=2, device="cuda:99")
    before = set(_children_named("vizdoom"))
    with pytest.raises(ValueError, match="BatchedDoomEnv: num_envs must be an int >= 1, got 0"):
        BatchedDoomEnv(num_envs=0)
    with pytest.raises(ValueError, match=r"BatchedGraspEnv: device must be 'cpu', 'cuda' or 'cuda:<index>', got 'tpu'"):
        BatchedGraspEnv(num_envs=2, device="tpu")
    assert set(_children_named("vizdoom")) == before


def test_a_failing_engine_constructor_closes_the_engines_already_started():
    before = set(_children_named("vizdoom"))
    built = []

    def make():
        if len(built) == 2:
            raise OSError("disk full")
        built.append(DoomTwoRoutesEnv(**DOOM))
        return built[-1]

    with pytest.raises(OSError, match="disk full"):
        BatchedEngineEnv(make, num_envs=3)
    assert len(built) == 2 and not set(_children_named("vizdoom")) - before
    assert not any(Path(engine.scratch_dir).exists() for engine in built)


# ---------------------------------------------------------------- grasp
def test_grasp_specs_and_pixels_match_the_gymnasium_env():
    env = BatchedGraspEnv(num_envs=2, seed=1, obs_mode="pixels", width=32, height=32, max_steps=5)
    try:
        check_env_specs(env)
        env.set_seed(1)
        td = env.reset()
        assert td["pixels"].shape == (2, 3, 32, 32) and td["ee_pose"].shape == (2, 3)
        td["action"] = torch.tensor([PLUS_Y, PLUS_Y])
        out = env.step(td)["next"]
    finally:
        env.close()
    alone = JacoGraspEnv(obs_mode="pixels", width=32, height=32, max_steps=5)
    try:
        alone.np_random = _slot_generator(1, 1)
        alone.reset()
        obs, *_ = alone.step(PLUS_Y)
    finally:
        alone.close()
    expected = torch.from_numpy(obs["pixels"]).permute(2, 0, 1).float() / 255
    assert torch.equal(out["pixels"][1], expected) and torch.equal(out["ee_pose"][1], torch.from_numpy(obs["ee_pose"]))


def test_grasp_disconnected_client_names_the_slot_and_close_releases_every_client():
    env = BatchedGraspEnv(num_envs=2, seed=0, **GRASP)
    clients = [engine._scene._client for engine in env.engines]
    try:
        td = env.reset().set("action", torch.full((2,), PLUS_Y))
        pybullet.disconnect(physicsClientId=clients[1])
        with pytest.raises(
            EngineSlotError, match=r"BatchedGraspEnv\(num_envs=2\): the engine of slot 1 failed during step"
        ):
            env.step(td)
    finally:
        env.close()
    assert not any(pybullet.isConnected(physicsClientId=client) for client in clients)


# ---------------------------------------------------------------- batched evaluation
def _grasp_script(obs: torch.Tensor) -> torch.Tensor:
    """+y until past the wall, then grasp: successes, collisions (the noisy gap) and timeouts all happen."""
    return torch.where(obs[..., 1] > 0.15, GRASP_ACTION, PLUS_Y)


def _replay_slots(seed: int, quotas: list[int], max_steps: int) -> tuple[int, list[int]]:
    """Brute force: each slot's gymnasium env alone, on its own generator, plays its quota of episodes."""
    successes, lengths = 0, []
    env = JacoGraspEnv(**GRASP)
    try:
        for slot, quota in enumerate(quotas):
            env.np_random = _slot_generator(seed, slot)
            for _ in range(quota):
                obs, _ = env.reset()
                for length in range(1, max_steps + 1):  # noqa: B007 (the episode's length, read after the loop)
                    action = int(_grasp_script(torch.from_numpy(obs["observation"])))
                    obs, reward, terminated, truncated, _ = env.step(action)
                    if terminated or truncated:
                        break
                successes += int(reward > 0)
                lengths.append(length)
    finally:
        env.close()
    return successes, lengths


def test_batched_evaluation_matches_a_per_slot_replay_and_wastes_no_frames():
    env = BatchedGraspEnv(num_envs=2, seed=4, **GRASP)
    policy = TensorDictModule(_grasp_script, in_keys=["observation"], out_keys=["action"])
    try:
        result = evaluate_success(env, policy, episodes=7, max_steps=GRASP["max_steps"])
        assert result.frames == env.engine_steps, "a slot past its quota took engine steps"
        env.set_seed(4)
        again = evaluate_success(env, policy, episodes=7, max_steps=GRASP["max_steps"])
    finally:
        env.close()
    successes, lengths = _replay_slots(4, [4, 3], GRASP["max_steps"])
    assert result.successes == successes and result.mean_length == pytest.approx(sum(lengths) / 7)
    assert result.frames == sum(lengths)
    assert 0 < successes < 7 and min(lengths) < GRASP["max_steps"], "all outcomes alike: the check is vacuous"
    assert again == result  # deterministic under a seed


def test_batched_doom_evaluation_stops_each_slot_at_its_quota():
    env = BatchedDoomEnv(num_envs=4, seed=2, **DOOM)
    turn = TensorDictModule(lambda pixels: torch.full(pixels.shape[:1], 1), in_keys=["pixels"], out_keys=["action"])
    try:
        result = evaluate_success(env, turn, episodes=6, max_steps=5)  # quotas 2, 2, 1, 1; each episode 5 steps
    finally:
        env.close()
    assert result.episodes == 6 and result.mean_length == 5.0 and result.frames == env.engine_steps == 30

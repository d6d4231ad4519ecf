"""The slip cliff-walk as a gymnasium env, and its agreement with the TorchRL env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from test_cliff_env import chi_square_critical, transition_chi_square
from torchrl.envs import GymEnv
from torchrl.envs.utils import check_env_specs

import torchrl_lp.envs  # noqa: F401  (registers the gymnasium ids)
from torchrl_lp.envs import DEFAULT_LAYOUT, SlipCliffEnv, SlipCliffGymEnv
from torchrl_lp.mdp.cliff_layout import LEFT, RIGHT, UP, transition_probabilities

ENV_ID = "torchrl_lp/SlipCliff-v0"


def test_passes_gymnasium_env_checker():
    check_env(SlipCliffGymEnv(), skip_render_check=True)
    check_env(gym.make(ENV_ID, layout="S~~G\nCCCC", p_slip=0.5, max_steps=4).unwrapped, skip_render_check=True)


def test_observation_contract_and_short_path():
    env = gym.make(ENV_ID, p_slip=0.0)
    obs, info = env.reset(seed=0)
    assert obs["observation"] == 18 and obs["position"].tolist() == [3, 0]
    assert obs["success"].dtype == np.bool_ and obs["success"].shape == (1,) and not obs["risk_area"][0]
    for t in range(1, 6):
        obs, reward, terminated, truncated, info = env.step(RIGHT)
        assert obs["position"].tolist() == [3, t]
        assert bool(obs["risk_area"][0]) == (t < 5)
        assert bool(obs["success"][0]) == (t == 5) and reward == float(t == 5)
        assert terminated == (t == 5) and not truncated
        assert env.observation_space.contains(obs)


def test_truncation_and_cliff():
    env = SlipCliffGymEnv(max_steps=3)
    env.reset(seed=0)
    outcomes = [env.step(LEFT)[2:4] for _ in range(3)]
    assert outcomes == [(False, False), (False, False), (False, True)]
    env = SlipCliffGymEnv(p_slip=1.0)
    env.reset(seed=0)
    env.step(RIGHT)  # S is not a slip cell
    obs, reward, terminated, truncated, _ = env.step(UP)  # from (3, 1) a sure slip: down into C
    assert obs["position"].tolist() == [4, 1] and terminated and reward == 0.0 and not obs["success"][0]


def test_seeded_reset_is_deterministic():
    def positions(seed: int) -> list[list[int]]:
        env = SlipCliffGymEnv(p_slip=0.5, max_steps=200)
        env.reset(seed=seed)
        trace = []
        for _ in range(40):
            obs, _, terminated, truncated, _ = env.step(RIGHT if len(trace) % 3 else UP)
            trace.append(obs["position"].tolist())
            if terminated or truncated:
                env.reset()
        return trace

    assert positions(5) == positions(5)
    assert positions(5) != positions(6)


def test_render_ansi():
    env = SlipCliffGymEnv(render_mode="ansi")
    env.reset(seed=0)
    assert env.render().split("\n")[3] == "A~~~~G"


@pytest.mark.parametrize("action", [4, -1, 1.5, "up"])
def test_bad_action_raises(action):
    env = SlipCliffGymEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be an integer in"):
        env.step(action)


def test_bad_arguments_raise():
    with pytest.raises(RuntimeError, match="reset"):
        SlipCliffGymEnv().step(0)
    with pytest.raises(ValueError, match="p_slip"):
        SlipCliffGymEnv(p_slip=-1)
    with pytest.raises(ValueError, match="max_steps"):
        gym.make(ENV_ID, max_steps=0)
    with pytest.raises(ValueError, match="exactly one start"):
        SlipCliffGymEnv("..G")
    with pytest.raises(ValueError, match="render_mode"):
        SlipCliffGymEnv(render_mode="human")


def test_torchrl_gymenv_keeps_the_env_contract():
    env = GymEnv(ENV_ID, categorical_action_encoding=True)
    check_env_specs(env)
    td = env.rollout(50, policy=lambda td: td.set("action", torch.tensor(RIGHT)))
    for key in ("observation", "position", "success", "risk_area", "reward", "terminated", "truncated"):
        assert ("next", key) in td.keys(include_nested=True)
    assert td["next", "success"].shape == (td.shape[0], 1) and td["next", "success"].dtype == torch.bool
    assert td["next", "success"].sum() == td["next", "reward"].sum() <= 1
    assert td["next", "observation"].dtype == torch.int64 and td["next", "observation"].shape == td.shape


def _short_path_outcomes_gym(episodes: int, seed: int) -> np.ndarray:
    """Counts of (fell after 2, 3, 4, 5 actions, succeeded) walking right from S on the default layout."""
    env = SlipCliffGymEnv(p_slip=0.1)
    env.reset(seed=seed)
    counts = np.zeros(5, dtype=np.int64)
    for _ in range(episodes):
        env.reset()
        for t in range(1, 6):
            obs, reward, terminated, _, _ = env.step(RIGHT)
            if terminated:
                counts[4 if reward else t - 2] += 1
                break
    return counts


def _short_path_outcomes_torch(episodes: int, seed: int) -> np.ndarray:
    env = SlipCliffEnv(p_slip=0.1, batch_size=[episodes], seed=seed)
    td = env.rollout(5, policy=lambda td: td.set("action", torch.full((episodes,), RIGHT)), break_when_any_done=False)
    terminated = td["next", "terminated"].squeeze(-1)
    first = terminated.long().argmax(dim=-1)  # every first episode ends within 5 steps (later ones are ignored)
    success = td["next", "success"].squeeze(-1)[torch.arange(episodes), first]
    outcome = torch.where(success, 4, first - 1)
    return torch.bincount(outcome, minlength=5).numpy()


def test_both_envs_have_the_same_short_path_statistics():
    """Walking right from S: outcome counts of 6000 gym episodes and 6000 torch episodes, each against the exact
    multinomial (0.1, 0.09, 0.081, 0.0729, 0.6561) and against each other (2 x 5 homogeneity chi-square, df 4), at a
    1e-6 false-alarm level."""
    exact = np.array([0.1, 0.09, 0.081, 0.0729, 0.6561])
    episodes = 6000
    gym_counts, torch_counts = _short_path_outcomes_gym(episodes, seed=0), _short_path_outcomes_torch(episodes, seed=0)
    assert gym_counts.sum() == torch_counts.sum() == episodes
    critical = chi_square_critical(4)
    for counts in (gym_counts, torch_counts):
        assert ((counts - episodes * exact) ** 2 / (episodes * exact)).sum() < critical, counts
    pooled = (gym_counts + torch_counts) / (2 * episodes)
    homogeneity = sum(((c - episodes * pooled) ** 2 / (episodes * pooled)).sum() for c in (gym_counts, torch_counts))
    assert homogeneity < critical, (gym_counts, torch_counts)


def test_gym_random_walk_matches_the_transition_model_of_the_torch_env():
    """Random-walk transition counts of the gym env against the exact model both envs share (chi-square, 1e-6 level)."""
    env = SlipCliffGymEnv(p_slip=0.3)
    env.reset(seed=1)
    env.action_space.seed(1)
    n = env.layout.n_cells
    counts = torch.zeros(n, 4, n, dtype=torch.float64)
    cell = env.layout.start_cell
    for _ in range(30_000):
        action = int(env.action_space.sample())
        obs, _, terminated, truncated, _ = env.step(action)
        counts[cell, action, obs["observation"]] += 1
        cell = obs["observation"]
        if terminated or truncated:
            cell = env.reset()[0]["observation"]
    stat, df, impossible = transition_chi_square(counts, transition_probabilities(DEFAULT_LAYOUT, p_slip=0.3))
    assert impossible == 0 and stat < chi_square_critical(df), (stat, df)

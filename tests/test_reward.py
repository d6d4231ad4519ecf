"""BinarySuccessReward on a real env: reward is 1 exactly on steps that reach the goal."""

import pytest
import torch
from torchrl.envs import GymEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_lp.envs import SlipCliffEnv
from torchrl_lp.transforms import BinarySuccessReward


def test_reward_is_the_success_flag_and_specs_hold():
    env = TransformedEnv(SlipCliffEnv(batch_size=[64], seed=0), BinarySuccessReward())
    check_env_specs(env)
    rollout = env.rollout(60, break_when_any_done=False)
    success = rollout["next", "success"]
    assert success.any(), "no episode reached the goal: the check would be vacuous"
    assert torch.equal(rollout["next", "reward"], success.float())
    assert (env.reward_spec.space.low == 0.0).all() and (env.reward_spec.space.high == 1.0).all()


def test_offline_forward_rewrites_collected_rewards():
    rollout = SlipCliffEnv(batch_size=[8], seed=1).rollout(30, break_when_any_done=False)
    rollout["next", "reward"] = torch.full_like(rollout["next", "reward"], 5.0)
    out = BinarySuccessReward()(rollout)
    assert torch.equal(out["next", "reward"], out["next", "success"].float())


def test_env_without_success_flag_is_rejected():
    with pytest.raises(KeyError, match="no 'success' entry"):
        _ = TransformedEnv(GymEnv("FrozenLake-v1"), BinarySuccessReward()).reward_spec  # building the spec raises

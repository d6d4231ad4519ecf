"""Tests of the paper's models (Fig. 7) and the TorchRL actor factories."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from torchrl_lp.models import (
    MCConvQNet,
    MLPQNet,
    PPOConvNet,
    PPOMLPNet,
    QTable,
    make_ppo_actor_critic,
    make_q_value_actor,
)

torch.set_num_threads(1)


def test_q_table_zero_init_and_indexing():
    table = QTable(num_states=5, num_actions=4)
    assert table.table.shape == (5, 4) and bool((table.table == 0).all())
    with torch.no_grad():
        table.table.copy_(torch.arange(20.0).reshape(5, 4))
    obs = torch.tensor([[0, 4], [2, 2]])
    torch.testing.assert_close(table(obs), torch.arange(20.0).reshape(5, 4)[obs])
    with_dim = QTable(num_states=5, num_actions=4, init_value=0.5, observation_has_feature_dim=True)
    assert with_dim(torch.tensor([[1], [3]])).shape == (2, 4)
    assert bool((with_dim.table == 0.5).all())


@pytest.mark.parametrize(
    "obs,error,match",
    [
        (torch.tensor([5]), ValueError, r"\[0, 5\)"),
        (torch.tensor([-1]), ValueError, r"\[0, 5\)"),
        (torch.tensor([0.0]), TypeError, "integer"),
    ],
)
def test_q_table_rejects_bad_observations(obs, error, match):
    with pytest.raises(error, match=match):
        QTable(num_states=5, num_actions=2)(obs)


def test_q_value_actor_is_greedy():
    table = QTable(num_states=3, num_actions=4)
    with torch.no_grad():
        table.table.copy_(torch.tensor([[0.0, 2.0, 1.0, 0.0], [3.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 5.0]]))
    actor = make_q_value_actor(table, num_actions=4)
    td = actor(TensorDict({"observation": torch.tensor([0, 1, 2])}, [3]))
    assert td["action"].tolist() == [1, 0, 3]
    torch.testing.assert_close(td["chosen_action_value"].squeeze(-1), torch.tensor([2.0, 3.0, 5.0]))
    one_hot = make_q_value_actor(table, num_actions=4, action_space="one_hot")(
        TensorDict({"observation": torch.tensor([2])}, [1])
    )
    assert one_hot["action"].long().argmax(-1).tolist() == [3]
    with pytest.raises(ValueError, match="action_space"):
        make_q_value_actor(table, num_actions=4, action_space="discrete")


def linear_layers(module: nn.Module) -> list[tuple[int, int]]:
    return [(m.in_features, m.out_features) for m in module.modules() if isinstance(m, nn.Linear)]


def conv_layers(module: nn.Module) -> list[tuple[int, int, int, int]]:
    return [
        (m.in_channels, m.out_channels, m.kernel_size[0], m.stride[0])
        for m in module.modules()
        if isinstance(m, nn.Conv2d)
    ]


def test_mc_network_matches_figure_7():
    net = MCConvQNet(num_actions=3)
    assert conv_layers(net) == [(3, 64, 5, 2), (64, 128, 4, 2)]
    assert linear_layers(net) == [(1152, 512), (512, 256), (256, 3)]  # 64x64 -> 30 -> 15 -> 6 -> 3: 128 * 3 * 3
    assert sum(isinstance(m, nn.MaxPool2d) for m in net.modules()) == 2


def test_mc_network_uint8_equals_scaled_float_and_keeps_batch_dims():
    torch.manual_seed(0)
    net = MCConvQNet(num_actions=3)
    images = torch.randint(0, 256, (2, 5, 3, 64, 64), dtype=torch.uint8)
    out = net(images)
    assert out.shape == (2, 5, 3)
    torch.testing.assert_close(out, net(images.float() / 255.0))
    torch.testing.assert_close(out[1, 2], net(images[1, 2]))


def test_networks_size_themselves_for_other_images():
    assert MCConvQNet(num_actions=2, image_size=(84, 84))(torch.zeros(1, 3, 84, 84)).shape == (1, 2)
    logits, value = PPOConvNet(num_actions=2, image_size=(96, 80))(torch.zeros(4, 3, 96, 80))
    assert logits.shape == (4, 2) and value.shape == (4, 1)
    with pytest.raises(ValueError, match=r"\[\*batch, 3, H, W\]"):
        MCConvQNet(num_actions=2)(torch.zeros(1, 64, 64, 3))


def test_ppo_network_matches_figure_7():
    net = PPOConvNet(num_actions=5)
    assert [c[:3] for c in conv_layers(net)] == [(3, 16, 4), (16, 32, 4), (32, 64, 4)]
    assert sum(isinstance(m, nn.MaxPool2d) for m in net.modules()) == 3
    heads = linear_layers(net.policy_head), linear_layers(net.value_head)
    assert heads[0][0][1] == 150 and heads[0][-1] == (150, 5)
    assert heads[1][0][1] == 150 and heads[1][-1] == (150, 1)


def test_mlp_variants():
    assert MLPQNet(in_features=6, num_actions=3)(torch.zeros(2, 7, 6)).shape == (2, 7, 3)
    logits, value = PPOMLPNet(in_features=6, num_actions=3)(torch.zeros(2, 6))
    assert logits.shape == (2, 3) and value.shape == (2, 1)


@pytest.mark.parametrize(
    "net,in_key,obs",
    [
        (PPOMLPNet(in_features=4, num_actions=3), "observation", torch.randn(6, 4)),
        (PPOConvNet(num_actions=3), "pixels", torch.randint(0, 256, (6, 3, 64, 64), dtype=torch.uint8)),
    ],
)
def test_ppo_actor_critic_share_the_torso(net, in_key, obs):
    actor, critic = make_ppo_actor_critic(net, num_actions=3, in_key=in_key)
    td = critic(actor(TensorDict({in_key: obs}, [6])))
    assert td["action"].dtype == torch.long and td["action"].shape == (6,)
    expected_logits, expected_value = net(obs)
    torch.testing.assert_close(td["logits"], expected_logits)
    torch.testing.assert_close(td["state_value"], expected_value)
    log_prob = torch.distributions.Categorical(logits=expected_logits).log_prob(td["action"])
    torch.testing.assert_close(td["action_log_prob"], log_prob)
    torso_params = (
        {id(p) for p in net.conv.parameters()} if hasattr(net, "conv") else {id(p) for p in net.mlp.parameters()}
    )
    assert torso_params <= {id(p) for p in actor.parameters()}
    assert torso_params <= {id(p) for p in critic.parameters()}

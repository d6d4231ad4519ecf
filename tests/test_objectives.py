"""Tests of the LP losses against hand-computed targets, brute-force references and the real TorchRL base losses."""

from __future__ import annotations

import copy
import re

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import ClipPPOLoss, DQNLoss, SoftUpdate, ValueEstimators
from torchrl.objectives.value import GAE

from torchrl_lp.models import MLPQNet, PPOMLPNet, QTable, make_ppo_actor_critic, make_q_value_actor
from torchrl_lp.objectives import ClipPPOLPLoss, DQNLPLoss, MCLPLoss, monte_carlo_returns

torch.set_num_threads(1)

# The tests drive target parameters by hand; TorchRL warns when no target updater is attached.
pytestmark = pytest.mark.filterwarnings("ignore:No target network updater:UserWarning")

N_STATES, N_ACTIONS = 12, 3


def brute_force_loop_mask(states: list[int]) -> list[bool]:
    """phi_t = False iff some i < t < j of the episode has states[i] == states[j]."""
    n = len(states)
    return [not any(states[i] == states[j] for i in range(t) for j in range(t + 1, n)) for t in range(n)]


def random_episode(generator, *, length, terminated=True):
    """A random walk over N_STATES cells (revisits make loops); flat layout [length]."""
    cells = torch.randint(0, N_STATES, (length + 1,), generator=generator)
    actions = torch.randint(0, N_ACTIONS, (length,), generator=generator)
    done = torch.zeros(length, 1, dtype=torch.bool)
    done[-1] = True
    reward = torch.zeros(length, 1)
    reward[-1] = float(terminated and bool(torch.rand((), generator=generator) < 0.5))
    phi = torch.tensor(brute_force_loop_mask(cells[:-1].tolist())).unsqueeze(-1)
    return TensorDict(
        {
            "observation": cells[:-1],
            "action": actions,
            "loop_mask": phi,
            "next": {
                "observation": cells[1:],
                "reward": reward,
                "done": done,
                "terminated": done & terminated,
                "truncated": done & (not terminated),
            },
        },
        [length],
    )


def q_table_actor(generator=None):
    table = QTable(num_states=N_STATES, num_actions=N_ACTIONS)
    if generator is not None:
        with torch.no_grad():
            table.table.copy_(torch.rand(N_STATES, N_ACTIONS, generator=generator))
    return make_q_value_actor(table, num_actions=N_ACTIONS), table


def table_of(loss) -> torch.Tensor:
    return loss.value_network_params["module", "0", "module", "table"]


def targets_from_gradient(loss, td) -> torch.Tensor:
    """With a Q-table, loss_function="half_l2" and reduction="sum", d loss / d Q(s_t, a_t) = Q(s_t, a_t) - y_t (each
    (s_t, a_t) distinct): the targets the loss regressed on."""
    table = table_of(loss)
    table.grad = None
    loss(td)["loss"].backward()
    obs, act = td["observation"], td["action"]
    return (table.detach()[obs, act] - table.grad[obs, act]).unsqueeze(-1)


def distinct_transitions():
    """Five transitions with distinct (s, a): LP non-terminal (phi 1, phi 0), terminal with phi 0, truncated (phi 1 and
    phi 0)."""
    return TensorDict(
        {
            "observation": torch.tensor([0, 1, 2, 3, 4]),
            "action": torch.tensor([0, 1, 2, 0, 1]),
            "loop_mask": torch.tensor([[True], [False], [False], [True], [False]]),
            "next": {
                "observation": torch.tensor([5, 6, 7, 8, 9]),
                "reward": torch.tensor([[0.0], [0.0], [1.0], [0.0], [0.0]]),
                "done": torch.tensor([[False], [False], [True], [True], [True]]),
                "terminated": torch.tensor([[False], [False], [True], [False], [False]]),
                "truncated": torch.tensor([[False], [False], [False], [True], [True]]),
            },
        },
        [5],
    )


# --------------------------------------------------------------------------------------------------------------- DQN


@pytest.mark.parametrize("gamma", [1.0, 0.9])
def test_dqn_lp_targets_by_hand(gamma):
    actor, table = q_table_actor(torch.Generator().manual_seed(0))
    q = table.table.detach().clone()
    loss = DQNLPLoss(actor, gamma=gamma, delay_value=False, loss_function="half_l2", reduction="sum")
    y = targets_from_gradient(loss, distinct_transitions()).squeeze(-1)
    expected = torch.stack(
        [
            gamma * q[5].max(),  # non-terminal, phi = 1: r + gamma max_a Q(s', a)
            torch.tensor(0.0),  # non-terminal inside a loop: times phi = 0
            torch.tensor(1.0),  # terminal: r, whatever phi
            gamma * q[8].max(),  # truncated, phi = 1: bootstraps
            torch.tensor(0.0),  # truncated inside a loop
        ]
    )
    torch.testing.assert_close(y, expected)


def test_dqn_lp_float_mask_equals_bool_mask():
    data = distinct_transitions()
    actor, _ = q_table_actor(torch.Generator().manual_seed(1))
    loss = DQNLPLoss(actor, delay_value=False, loss_function="half_l2", reduction="sum")
    bool_targets = targets_from_gradient(loss, data)
    data["loop_mask"] = data["loop_mask"].float()
    torch.testing.assert_close(targets_from_gradient(loss, data), bool_targets)


@pytest.mark.parametrize("double_dqn", [False, True])
def test_dqn_lp_with_target_network_masks_base_target(double_dqn):
    torch.manual_seed(0)
    actor = make_q_value_actor(MLPQNet(in_features=4, num_actions=N_ACTIONS, hidden=(16,)), num_actions=N_ACTIONS)
    loss = DQNLPLoss(actor, delay_value=True, double_dqn=double_dqn, gamma=0.95, reduction="none")
    # Target parameters differ from the online ones, so the reference must use the right set for each role.
    loss.target_value_network_params.apply(lambda p: p.data.add_(0.3 * torch.randn_like(p)))
    data = TensorDict(
        {
            "observation": torch.randn(6, 4),
            "action": torch.randint(0, N_ACTIONS, (6,)),
            "loop_mask": torch.tensor([[True], [False], [True], [False], [True], [False]]),
            "next": {
                "observation": torch.randn(6, 4),
                "reward": torch.tensor([[0.0], [0.0], [1.0], [1.0], [0.0], [0.0]]),
                "done": torch.tensor([[False], [False], [True], [True], [True], [True]]),
                "terminated": torch.tensor([[False], [False], [True], [True], [False], [False]]),
            },
        },
        [6],
    )
    net = loss.value_network
    with loss.value_network_params.to_module(net):
        pred = net(data.clone())["action_value"].gather(-1, data["action"].unsqueeze(-1))
        online_next = net(data["next"].clone())["action_value"]
    with loss.target_value_network_params.to_module(net):
        target_next = net(data["next"].clone())["action_value"]
    if double_dqn:
        next_value = target_next.gather(-1, online_next.argmax(-1, keepdim=True))
    else:
        next_value = target_next.max(-1, keepdim=True).values
    reward, terminated = data["next", "reward"], data["next", "terminated"]
    y = torch.where(terminated, reward, (reward + 0.95 * next_value) * data["loop_mask"].float())
    torch.testing.assert_close(loss(data)["loss"], (pred - y).squeeze(-1).pow(2).detach())


@pytest.mark.parametrize("double_dqn", [False, True])
@pytest.mark.parametrize("loss_function", ["l2", "smooth_l1"])
def test_dqn_lp_off_equals_torchrl_dqn(double_dqn, loss_function):
    torch.manual_seed(1)
    actor = make_q_value_actor(MLPQNet(in_features=4, num_actions=N_ACTIONS, hidden=(16,)), num_actions=N_ACTIONS)
    ours = DQNLPLoss(
        copy.deepcopy(actor), loop_penalty=False, gamma=0.9, double_dqn=double_dqn, loss_function=loss_function
    )
    base = DQNLoss(copy.deepcopy(actor), double_dqn=double_dqn, loss_function=loss_function)
    base.make_value_estimator(ValueEstimators.TD0, gamma=0.9)
    noise = {k: 0.2 * torch.randn_like(v) for k, v in base.target_value_network_params.flatten_keys().items()}
    for loss in (ours, base):
        for k, v in loss.target_value_network_params.flatten_keys().items():
            v.data.add_(noise[k])
    data = distinct_transitions().exclude("loop_mask")
    data["observation"] = torch.randn(5, 4)
    data["next", "observation"] = torch.randn(5, 4)
    out_ours, out_base = ours(data.clone()), base(data.clone())
    torch.testing.assert_close(out_ours["loss"], out_base["loss"])
    out_ours["loss"].backward()
    out_base["loss"].backward()
    for (k, p), (_, p_base) in zip(
        ours.value_network_params.flatten_keys().items(), base.value_network_params.flatten_keys().items()
    ):
        torch.testing.assert_close(p.grad, p_base.grad, msg=str(k))


def test_dqn_lp_target_network_follows_soft_updates():
    torch.manual_seed(2)
    actor = make_q_value_actor(MLPQNet(in_features=4, num_actions=N_ACTIONS, hidden=(8,)), num_actions=N_ACTIONS)
    loss = DQNLPLoss(actor, delay_value=True)
    updater = SoftUpdate(loss, eps=0.75)
    data = distinct_transitions()
    data["observation"], data["next", "observation"] = torch.randn(5, 4), torch.randn(5, 4)
    optimizer = torch.optim.SGD(loss.parameters(), lr=0.5)
    loss(data)["loss"].backward()
    optimizer.step()
    online = loss.value_network_params.flatten_keys().clone().detach()
    target_before = loss.target_value_network_params.flatten_keys().clone()
    assert any(not torch.equal(online[k], target_before[k]) for k in online.keys())
    updater.step()
    for k in online.keys():
        expected = 0.75 * target_before[k] + 0.25 * online[k]
        torch.testing.assert_close(loss.target_value_network_params.flatten_keys()[k], expected)


def q_learning_reference(q: torch.Tensor, episode: TensorDict, *, alpha: float, gamma: float) -> torch.Tensor:
    """Algorithm 1 by hand: one update per transition, in order, Q(s, a) += alpha * (y - Q(s, a))."""
    q = q.clone()
    for t in range(episode.shape[0]):
        s, a, s_next = int(episode["observation"][t]), int(episode["action"][t]), int(episode["next", "observation"][t])
        r = float(episode["next", "reward"][t])
        if bool(episode["next", "terminated"][t]):
            y = r
        else:
            y = (r + gamma * float(q[s_next].max())) * float(episode["loop_mask"][t])
        q[s, a] += alpha * (y - q[s, a])
    return q


@pytest.mark.parametrize("gamma", [1.0, 0.6])
def test_tabular_sgd_equals_q_learning(gamma):
    generator = torch.Generator().manual_seed(2)
    actor, table = q_table_actor(generator)
    loss = DQNLPLoss(actor, gamma=gamma, delay_value=False, loss_function="half_l2", reduction="sum")
    optimizer = torch.optim.SGD(loss.parameters(), lr=0.1)
    q_ref = table_of(loss).detach().clone()
    for episode_index in range(6):
        episode = random_episode(generator, length=15, terminated=episode_index % 3 != 2)
        assert not bool(episode["loop_mask"].all()), "the random walk should revisit cells"
        q_ref = q_learning_reference(q_ref, episode, alpha=0.1, gamma=gamma)
        for t in range(episode.shape[0]):
            optimizer.zero_grad()
            loss(episode[t : t + 1])["loss"].backward()
            optimizer.step()
        torch.testing.assert_close(table_of(loss).detach(), q_ref)


def test_tabular_sgd_on_a_batch_equals_simultaneous_updates():
    generator = torch.Generator().manual_seed(3)
    actor, _ = q_table_actor(generator)
    loss = DQNLPLoss(actor, delay_value=False, loss_function="half_l2", reduction="sum")
    episode = random_episode(generator, length=20)
    q = table_of(loss).detach().clone()
    expected = q.clone()
    for t in range(20):  # every target from the pre-update table, updates summed (repeated (s, a) included)
        s, a, s_next = int(episode["observation"][t]), int(episode["action"][t]), int(episode["next", "observation"][t])
        r = float(episode["next", "reward"][t])
        y = (
            r
            if bool(episode["next", "terminated"][t])
            else (r + float(q[s_next].max())) * float(episode["loop_mask"][t])
        )
        expected[s, a] += 0.1 * (y - q[s, a])
    optimizer = torch.optim.SGD(loss.parameters(), lr=0.1)
    loss(episode)["loss"].backward()
    optimizer.step()
    torch.testing.assert_close(table_of(loss).detach(), expected)


def test_half_l2_is_half_of_torchrl_l2():
    data = distinct_transitions()
    actor, _ = q_table_actor(torch.Generator().manual_seed(4))
    half = DQNLPLoss(copy.deepcopy(actor), delay_value=False, loss_function="half_l2", reduction="sum")
    full = DQNLPLoss(copy.deepcopy(actor), delay_value=False, loss_function="l2", reduction="sum")
    torch.testing.assert_close(half(data)["loss"], 0.5 * full(data)["loss"])


def test_dqn_lp_missing_mask_names_the_key():
    actor, _ = q_table_actor()
    loss = DQNLPLoss(actor, delay_value=False)
    with pytest.raises(KeyError, match="'loop_mask'"):
        loss(distinct_transitions().exclude("loop_mask"))
    loss.set_keys(loop_mask=("lp", "phi"))
    assert ("lp", "phi") in loss.in_keys
    with pytest.raises(KeyError, match=r"\('lp', 'phi'\)"):
        loss(distinct_transitions())
    data = distinct_transitions()
    data["lp", "phi"] = data["loop_mask"]
    loss(data.exclude("loop_mask"))  # the renamed key is used


@pytest.mark.parametrize(
    "mask,match",
    [
        (torch.ones(5, dtype=torch.bool), "shape"),
        (torch.ones(5, 1, dtype=torch.long), "dtype"),
        (torch.full((5, 1), 2.0), "values"),
    ],
)
def test_dqn_lp_bad_mask(mask, match):
    actor, _ = q_table_actor()
    data = distinct_transitions()
    data.set("loop_mask", mask)
    with pytest.raises(ValueError, match=f"'loop_mask'.*{match}|{match}.*'loop_mask'"):
        DQNLPLoss(actor, delay_value=False)(data)


def test_dqn_lp_defaults_and_bad_arguments():
    actor, _ = q_table_actor()
    loss = DQNLPLoss(actor)
    assert float(loss.value_estimator.gamma) == 1.0
    assert "loop_mask" in loss.in_keys
    assert "loop_mask" not in DQNLPLoss(actor, loop_penalty=False).in_keys
    for gamma in (0.0, 1.5):
        with pytest.raises(ValueError, match="gamma must lie in"):
            DQNLPLoss(actor, gamma=gamma)
    with pytest.raises(ValueError, match="TD0 estimator only"):
        loss.make_value_estimator(ValueEstimators.TD1, gamma=1.0)
    loss.make_value_estimator(gamma=0.5)
    assert float(loss.value_estimator.gamma) == 0.5
    with pytest.raises(TypeError):
        DQNLPLoss(actor, False)  # keyword-only


# ---------------------------------------------------------------------------------------------------------------- MC


def brute_force_returns(reward: list[float], done: list[bool], gamma: float) -> list[float]:
    returns, running = [0.0] * len(reward), 0.0
    for t in reversed(range(len(reward))):
        running = reward[t] + (0.0 if done[t] else gamma * running)  # done[t]: step t ends its episode
        if done[t]:
            running = reward[t]
        returns[t] = running
    return returns


def random_rows(generator, batch, length):
    reward = (torch.rand(batch, length, 1, generator=generator) < 0.3).float()
    done = torch.rand(batch, length, 1, generator=generator) < 0.25
    done[:, -1] = True
    return reward, done


@pytest.mark.parametrize("gamma", [1.0, 0.9, 0.5])
def test_monte_carlo_returns_match_brute_force(gamma):
    reward, done = random_rows(torch.Generator().manual_seed(5), 4, 17)
    got = monte_carlo_returns(reward, done, gamma=gamma)
    for b in range(4):
        expected = brute_force_returns(reward[b, :, 0].tolist(), done[b, :, 0].tolist(), gamma)
        torch.testing.assert_close(got[b, :, 0], torch.tensor(expected), atol=1e-5, rtol=1e-5)
    flat = monte_carlo_returns(reward.reshape(-1, 1), done.reshape(-1, 1), gamma=gamma)
    torch.testing.assert_close(flat, got.reshape(-1, 1))


def test_monte_carlo_returns_reject_incomplete_episodes():
    reward = torch.zeros(6, 1)
    done = torch.tensor([[False], [True], [False], [False], [False], [False]])
    with pytest.raises(ValueError, match="1 episode"):
        monte_carlo_returns(reward, done)
    done[-1] = True
    traj_ids = torch.tensor([0, 0, 1, 1, 2, 2])  # episode 1 is cut at step 3 (id changes without done)
    with pytest.raises(ValueError, match="traj_ids"):
        monte_carlo_returns(reward, done, traj_ids=traj_ids)
    done[3] = True
    monte_carlo_returns(reward, done, traj_ids=traj_ids)
    with pytest.raises(ValueError, match=r"\[\*batch, T, 1\]"):
        monte_carlo_returns(torch.zeros(6), torch.ones(6, dtype=torch.bool))


def mc_batch(generator, batch=3, length=10):
    """[B, T] rows of complete terminated episodes with distinct cells per step (so targets can be read off the
    gradient of a Q-table) and a random loop mask."""
    reward, done = random_rows(generator, batch, length)
    n = batch * length
    return TensorDict(
        {
            "observation": torch.randperm(n, generator=generator).reshape(batch, length) % N_STATES,
            "action": torch.randint(0, N_ACTIONS, (batch, length), generator=generator),
            "loop_mask": torch.rand(batch, length, 1, generator=generator) < 0.7,
            "next": {
                "observation": torch.zeros(batch, length, dtype=torch.long),
                "reward": reward,
                "done": done,
                "terminated": done.clone(),
            },
        },
        [batch, length],
    )


def test_mc_lp_targets_are_masked_returns():
    generator = torch.Generator().manual_seed(6)
    data = mc_batch(generator, batch=1, length=N_STATES)
    data["observation"] = torch.arange(N_STATES).unsqueeze(0)  # distinct cells
    actor, _ = q_table_actor(generator)
    loss = MCLPLoss(actor, gamma=0.9, loss_function="half_l2", reduction="sum")
    y = targets_from_gradient(loss, data[0])
    expected = brute_force_returns(
        data["next", "reward"][0, :, 0].tolist(), data["next", "done"][0, :, 0].tolist(), 0.9
    )
    torch.testing.assert_close(
        y, torch.tensor(expected).unsqueeze(-1) * data["loop_mask"][0].float(), atol=1e-5, rtol=1e-5
    )


def test_mc_lp_tabular_sgd_is_the_every_visit_mc_update():
    generator = torch.Generator().manual_seed(7)
    actor, _ = q_table_actor(generator)
    loss = MCLPLoss(actor, loss_function="half_l2", reduction="sum")
    episode = random_episode(generator, length=20)
    q = table_of(loss).detach().clone()
    returns = brute_force_returns(episode["next", "reward"][:, 0].tolist(), episode["next", "done"][:, 0].tolist(), 1.0)
    expected = q.clone()
    for t in range(20):
        s, a = int(episode["observation"][t]), int(episode["action"][t])
        expected[s, a] += 0.01 * (returns[t] * float(episode["loop_mask"][t]) - q[s, a])
    optimizer = torch.optim.SGD(loss.parameters(), lr=0.01)
    loss(episode)["loss"].backward()
    optimizer.step()
    torch.testing.assert_close(table_of(loss).detach(), expected)


@pytest.mark.parametrize("gamma", [1.0, 0.8])
def test_mc_lp_off_equals_torchrl_dqn_with_td1(gamma):
    generator = torch.Generator().manual_seed(8)
    data = mc_batch(generator).exclude("loop_mask")
    actor, _ = q_table_actor(generator)
    ours = MCLPLoss(copy.deepcopy(actor), loop_penalty=False, gamma=gamma)
    base = DQNLoss(copy.deepcopy(actor), delay_value=False)
    base.make_value_estimator(ValueEstimators.TD1, gamma=gamma)
    torch.testing.assert_close(ours(data.clone())["loss"], base(data.clone())["loss"])


def test_mc_lp_stored_returns_serve_sampled_transitions():
    generator = torch.Generator().manual_seed(9)
    data = mc_batch(generator).reshape(-1)
    actor, _ = q_table_actor(generator)
    loss = MCLPLoss(actor, gamma=0.9, reduction="none")
    full = loss(data.clone())["loss"]
    loss.write_returns_to_go(data)
    assert data["return_to_go"].shape == data["next", "reward"].shape
    not_done = (~data["next", "done"].squeeze(-1)).nonzero().squeeze(-1)
    sample = torch.cat([torch.randperm(data.shape[0], generator=generator)[:6], not_done[:1]])  # ends mid-episode
    torch.testing.assert_close(loss(data[sample])["loss"], full[sample])
    with pytest.raises(ValueError, match="complete episodes"):
        loss(data[sample].exclude("return_to_go"))


def test_mc_lp_padded_rows_equal_flat_episodes():
    generator = torch.Generator().manual_seed(10)
    data = mc_batch(generator, batch=2, length=8)
    valid = torch.ones(2, 8, dtype=torch.bool)
    valid[0, 5:] = False  # row 0: its episodes end at step 4, then padding
    data["next", "done"][0, 4] = True
    data["next", "terminated"] = data["next", "done"].clone()
    data["next", "reward"][0, 5:] = 0.0
    data["collector", "mask"] = valid
    actor, _ = q_table_actor(generator)
    loss = MCLPLoss(actor, gamma=0.9)
    flat = data[valid].exclude("collector")
    torch.testing.assert_close(loss(data)["loss"], loss(flat)["loss"])


def test_mc_lp_keys_and_estimator_options():
    generator = torch.Generator().manual_seed(14)
    data = mc_batch(generator).reshape(-1)
    actor, _ = q_table_actor()  # zero-initialised
    loss = MCLPLoss(actor, reduction="none")
    assert float(loss.value_estimator.gamma) == 1.0
    assert "loop_mask" in loss.in_keys and ("next", "observation") not in loss.in_keys
    loss.set_keys(return_to_go=("stored", "G"), loop_mask="phi")
    data["phi"] = data.pop("loop_mask")
    loss.write_returns_to_go(data)
    assert ("stored", "G") in data.keys(include_nested=True)
    data["stored", "G"] = torch.full_like(data["stored", "G"], 2.0)  # the stored returns are what the loss uses
    torch.testing.assert_close(loss(data)["loss"], (2.0 * data["phi"].float().squeeze(-1)).pow(2))
    loss.make_value_estimator(gamma=0.5)
    assert float(loss.value_estimator.gamma) == 0.5 and loss.value_estimator.loop_mask_key == "phi"
    with pytest.raises(ValueError, match="Monte-Carlo estimator only"):
        loss.make_value_estimator(ValueEstimators.TD1)


def test_mc_lp_missing_mask_names_the_key():
    actor, _ = q_table_actor()
    with pytest.raises(KeyError, match="'loop_mask'"):
        MCLPLoss(actor)(mc_batch(torch.Generator().manual_seed(11)).exclude("loop_mask"))


# --------------------------------------------------------------------------------------------------------------- PPO


def ppo_setup(seed=0, batch=3, length=6):
    torch.manual_seed(seed)
    actor, critic = make_ppo_actor_critic(
        PPOMLPNet(in_features=4, num_actions=N_ACTIONS, hidden=(16,)), num_actions=N_ACTIONS, in_key="observation"
    )
    obs = torch.randn(batch, length + 1, 4)
    done = torch.zeros(batch, length, 1, dtype=torch.bool)
    done[:, -1] = True
    done[0, 2] = True
    terminated = done.clone()
    terminated[1, -1] = False  # row 1 ends truncated: GAE bootstraps there
    with torch.no_grad():
        data = actor(TensorDict({"observation": obs[:, :-1]}, [batch, length]))
    data["next"] = TensorDict(
        {
            "observation": obs[:, 1:],
            "reward": (torch.rand(batch, length, 1) < 0.3).float(),
            "done": done,
            "terminated": terminated,
            "truncated": done & ~terminated,
        },
        [batch, length],
    )
    data["loop_mask"] = torch.rand(batch, length, 1) < 0.6
    data["loop_mask"][0, 0] = False
    data["loop_mask"][0, 1] = True
    return actor, critic, data


PPO_KWARGS = dict(clip_epsilon=0.1, entropy_coeff=2e-4, normalize_advantage=True, loss_critic_type="l2")


def grads(loss):
    return [p.grad.clone() if p.grad is not None else torch.zeros_like(p) for p in loss.parameters()]


def test_ppo_lp_off_equals_torchrl_clip_ppo():
    actor, critic, data = ppo_setup()
    ours = ClipPPOLPLoss(copy.deepcopy(actor), copy.deepcopy(critic), loop_penalty=False, **PPO_KWARGS)
    base = ClipPPOLoss(copy.deepcopy(actor), copy.deepcopy(critic), **PPO_KWARGS)
    for loss in (ours, base):
        loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    out_ours, out_base = ours(data.exclude("loop_mask")), base(data.exclude("loop_mask"))
    for key in ("loss_objective", "loss_critic", "loss_entropy"):
        torch.testing.assert_close(out_ours[key], out_base[key])
    sum(v for k, v in out_ours.items() if k.startswith("loss_")).backward()
    sum(v for k, v in out_base.items() if k.startswith("loss_")).backward()
    for g, g_base in zip(grads(ours), grads(base)):
        torch.testing.assert_close(g, g_base)


def test_ppo_lp_masks_after_normalisation():
    """LP with normalize_advantage equals the base loss fed standardise(GAE advantage) * phi, unnormalised."""
    actor, critic, data = ppo_setup(seed=1)
    ours = ClipPPOLPLoss(copy.deepcopy(actor), copy.deepcopy(critic), **PPO_KWARGS)
    ours.make_value_estimator(ValueEstimators.GAE, gamma=1.0, lmbda=0.95)
    base = ClipPPOLoss(copy.deepcopy(actor), copy.deepcopy(critic), **{**PPO_KWARGS, "normalize_advantage": False})
    gae = GAE(gamma=1.0, lmbda=0.95, value_network=copy.deepcopy(critic))
    reference = gae(data.clone())
    advantage = reference["advantage"]
    standardised = (advantage - advantage.mean()) / advantage.std()
    reference["advantage"] = standardised * data["loop_mask"].float()
    out_ours, out_base = ours(data.clone()), base(reference)
    for key in ("loss_objective", "loss_critic", "loss_entropy"):
        torch.testing.assert_close(out_ours[key], out_base[key])
    # Masking before normalisation (what normalize_advantage=True would do to a pre-masked advantage) differs.
    premasked = data.clone()
    premasked["advantage"] = advantage * data["loop_mask"].float()
    premasked["value_target"] = reference["value_target"]
    undone = ClipPPOLoss(copy.deepcopy(actor), copy.deepcopy(critic), **PPO_KWARGS)(premasked)
    assert not torch.allclose(undone["loss_objective"], out_ours["loss_objective"])


def test_ppo_lp_masked_steps_contribute_no_policy_gradient():
    actor, critic, data = ppo_setup(seed=2)
    loss = ClipPPOLPLoss(actor, critic, reduction="none", **PPO_KWARGS)
    data["advantage"] = torch.randn(*data.shape, 1)
    data["value_target"] = torch.zeros(*data.shape, 1)
    observation = data["observation"].clone().requires_grad_(True)
    data["observation"] = observation
    out = loss(data)
    phi = data["loop_mask"].squeeze(-1)
    assert bool((out["loss_objective"][~phi] == 0).all())
    (gradient,) = torch.autograd.grad(out["loss_objective"].sum(), observation)
    per_step = gradient.abs().sum(-1)
    assert bool((per_step[~phi] == 0).all())
    assert bool((per_step[phi] > 0).all())


@pytest.mark.parametrize("mask_value_target", [False, True])
def test_ppo_lp_value_target_option(mask_value_target):
    actor, critic, data = ppo_setup(seed=3)
    data["advantage"] = torch.randn(*data.shape, 1)
    data["value_target"] = torch.randn(*data.shape, 1)
    ours = ClipPPOLPLoss(copy.deepcopy(actor), copy.deepcopy(critic), mask_value_target=mask_value_target, **PPO_KWARGS)
    base = ClipPPOLoss(copy.deepcopy(actor), copy.deepcopy(critic), **PPO_KWARGS)
    reference = data.clone()
    if mask_value_target:
        reference["value_target"] = data["value_target"] * data["loop_mask"].float()
    torch.testing.assert_close(ours(data.clone())["loss_critic"], base(reference)["loss_critic"])


def test_ppo_lp_missing_mask_names_the_key():
    actor, critic, data = ppo_setup()
    loss = ClipPPOLPLoss(actor, critic, **PPO_KWARGS)
    assert "loop_mask" in loss.in_keys
    with pytest.raises(KeyError, match="'loop_mask'"):
        loss(data.exclude("loop_mask"))


# ------------------------------------------------------------------------------------------------------- integration


def test_losses_read_the_loop_mask_transform_output():
    """The mask the project's LoopMaskTransform writes (key, shape, dtype) is what the losses consume."""
    from torchrl_lp.transforms import ExactMatch, LoopMaskTransform

    generator = torch.Generator().manual_seed(12)
    episodes = [random_episode(generator, length=9) for _ in range(3)]
    batch = torch.stack([e.exclude("loop_mask") for e in episodes])  # [B=3, T=9], one episode per row
    masked = LoopMaskTransform(ExactMatch("observation"))(batch.clone())
    brute = torch.stack([e["loop_mask"] for e in episodes])
    assert masked["loop_mask"].shape == masked["next", "done"].shape
    assert torch.equal(masked["loop_mask"], brute)
    actor, _ = q_table_actor(torch.Generator().manual_seed(13))
    for loss in (DQNLPLoss(copy.deepcopy(actor)), MCLPLoss(copy.deepcopy(actor))):
        reference = batch.clone()
        reference["loop_mask"] = brute
        torch.testing.assert_close(loss(masked)["loss"], loss(reference)["loss"])


# ------------------------------------------------------------------------------------------------- surprises removed


@pytest.mark.parametrize("loss_class", [DQNLPLoss, MCLPLoss])
def test_make_value_estimator_without_gamma_keeps_the_gamma(loss_class):
    actor, _ = q_table_actor()
    loss = loss_class(actor, gamma=0.7)
    loss.make_value_estimator()
    assert float(loss.value_estimator.gamma) == pytest.approx(0.7)
    loss.make_value_estimator(gamma=0.4)
    loss.make_value_estimator()
    assert float(loss.value_estimator.gamma) == pytest.approx(0.4)


def test_td0_estimator_reads_terminated_only():
    from torchrl_lp.objectives import LoopPenaltyTD0Estimator

    td = distinct_transitions()
    next_value = torch.full((5, 1), 0.5)
    estimator = LoopPenaltyTD0Estimator(gamma=0.9, value_network=None)
    with_done = estimator.value_estimate(td.clone(), next_value=next_value)
    without_done = estimator.value_estimate(td.clone().exclude(("next", "done")), next_value=next_value)
    torch.testing.assert_close(without_done, with_done)
    # By hand: terminal -> r; else (r + 0.9 * 0.5) * phi (truncated steps bootstrap).
    torch.testing.assert_close(with_done.squeeze(-1), torch.tensor([0.45, 0.0, 1.0, 0.45, 0.0]))
    # done stands in for a missing terminated (TorchRL's convention); both missing is a clear error.
    only_done = estimator.value_estimate(td.clone().exclude(("next", "terminated")), next_value=next_value)
    torch.testing.assert_close(only_done.squeeze(-1), torch.tensor([0.45, 0.0, 1.0, 0.0, 0.0]))
    with pytest.raises(KeyError, match=r"needs \('next', 'terminated'\) \(or, without it, \('next', 'done'\)\)"):
        estimator.value_estimate(td.clone().exclude(("next", "terminated"), ("next", "done")), next_value=next_value)


# The TorchRL hooks the LP losses override have no public equivalent. If this test fails after a TorchRL upgrade, the
# message says which hook changed; move the LP code to wherever TorchRL now does that step.
TORCHRL_HOOKS = [
    (
        ClipPPOLoss,
        "_maybe_normalize_advantage",
        ["self", "advantage", "tensordict", "update_norm"],
        "ClipPPOLPLoss multiplies the advantage by phi right after TorchRL's normalisation in this hook",
    ),
    (
        DQNLoss,
        "_forward_value_estimator_keys",
        ["self", "kwargs"],
        "DQNLPLoss / MCLPLoss forward the loop_mask / return_to_go keys to their estimator in this hook",
    ),
    (DQNLoss, "_set_in_keys", ["self"], "the LP losses add the loop-mask key to in_keys in this hook"),
    (ClipPPOLoss, "_set_in_keys", ["self"], "the LP losses add the loop-mask key to in_keys in this hook"),
]


@pytest.mark.parametrize(
    "base, name, params, why", TORCHRL_HOOKS, ids=[f"{b.__name__}.{n}" for b, n, _, _ in TORCHRL_HOOKS]
)
def test_torchrl_private_hooks_are_unchanged(base, name, params, why):
    import inspect

    import torchrl

    hook = getattr(base, name, None)
    assert hook is not None, f"TorchRL {torchrl.__version__} removed {base.__name__}.{name}; {why}."
    found = list(inspect.signature(hook).parameters)
    assert found == params, (
        f"TorchRL {torchrl.__version__} changed {base.__name__}.{name}{found} (was {params}); {why}."
    )


def test_torchrl_clip_ppo_forward_calls_the_normalisation_hook_once():
    import torchrl

    actor, critic, data = ppo_setup(seed=2)
    calls = []

    class Spy(ClipPPOLoss):
        def _maybe_normalize_advantage(self, advantage, tensordict, **kwargs):
            calls.append(advantage.shape)
            return super()._maybe_normalize_advantage(advantage, tensordict, **kwargs)

    Spy(actor, critic, **PPO_KWARGS)(data)
    assert calls == [data["loop_mask"].shape], (
        f"TorchRL {torchrl.__version__}'s ClipPPOLoss.forward called _maybe_normalize_advantage {len(calls)} times "
        "(was "
        "once, with the [*batch, 1] advantage): ClipPPOLPLoss would apply its loop mask wrongly or not at all."
    )


# ------------------------------------------------------------- assertions that mutation testing (make mutate) asked for


@pytest.mark.parametrize("shape, done_shape", [((1,), (1,)), ((4, 2), (4, 2)), ((4, 1), (4,))])
def test_monte_carlo_returns_shape_error_names_both_shapes(shape, done_shape):
    with pytest.raises(ValueError, match=rf"got {re.escape(str(shape))} and {re.escape(str(done_shape))}"):
        monte_carlo_returns(torch.zeros(shape), torch.ones(done_shape, dtype=torch.bool))


def test_monte_carlo_returns_incomplete_error_names_the_keys():
    with pytest.raises(
        ValueError, match=r"1 episode\(s\) do not end with \('next', 'done'\) = True .*\('collector', 'traj_ids'\)"
    ):
        monte_carlo_returns(torch.zeros(3, 1), torch.tensor([[True], [False], [False]]))


@pytest.mark.parametrize("gamma", [1.0, 0.5])
def test_monte_carlo_returns_zero_padding_and_stop_at_it(gamma):
    reward = torch.tensor([[1.0, 0.0, 1.0, 5.0, 5.0]]).unsqueeze(-1)
    done = torch.tensor([[False, True, True, False, False]]).unsqueeze(-1)  # padding (valid False) is not done
    valid = torch.tensor([[True, True, True, False, False]])
    returns = monte_carlo_returns(reward, done, gamma=gamma, valid=valid).squeeze(-1)
    torch.testing.assert_close(returns, torch.tensor([[1.0, 0.0, 1.0, 0.0, 0.0]]))
    cut = done.clone()
    cut[0, 2] = False  # the second episode now runs into the padding without ending
    with pytest.raises(ValueError, match="1 episode"):
        monte_carlo_returns(reward, cut, gamma=gamma, valid=valid)


def test_monte_carlo_estimator_defaults_and_what_it_reads_from_the_input():
    from torchrl_lp.objectives import MonteCarloReturnEstimator

    est = MonteCarloReturnEstimator()
    assert (est.gamma, est.loop_penalty) == (1.0, True)
    assert (est.loop_mask_key, est.return_key, est.traj_ids_key, est.valid_key) == (
        "loop_mask",
        "return_to_go",
        ("collector", "traj_ids"),
        ("collector", "mask"),
    )
    td = TensorDict(
        {
            "next": {"reward": torch.tensor([[1.0], [0.0], [1.0]]), "done": torch.tensor([[False], [True], [True]])},
            "loop_mask": torch.tensor([[True], [False], [True]]),
        },
        [3],
    )
    torch.testing.assert_close(est.value_estimate(td.clone()).squeeze(-1), torch.tensor([1.0, 0.0, 1.0]))
    padded = td.clone()
    padded["collector", "mask"] = torch.tensor([True, True, False])
    assert est.returns(padded).squeeze(-1).tolist() == [1.0, 0.0, 0.0]  # the padding mask is read
    changing = td.clone()
    changing["collector", "traj_ids"] = torch.tensor([0, 1, 1])  # step 0's episode ends without done
    with pytest.raises(ValueError, match="1 episode"):
        est.returns(changing)
    stored = td.clone()
    stored["return_to_go"] = torch.full((3, 1), 7.0)
    assert est.returns(stored).squeeze(-1).tolist() == [7.0, 7.0, 7.0]


def test_mc_lp_is_dqn_without_target_network_and_keeps_its_options():
    generator = torch.Generator().manual_seed(12)
    data = mc_batch(generator).reshape(-1).exclude("loop_mask")
    data["priority_weight"] = torch.rand(data.shape, generator=generator)
    actor, _ = q_table_actor(generator)
    ours = MCLPLoss(copy.deepcopy(actor), loop_penalty=False, action_space="categorical")
    base = DQNLoss(copy.deepcopy(actor), delay_value=False, action_space="categorical")
    base.make_value_estimator(ValueEstimators.TD1, gamma=1.0)
    torch.testing.assert_close(ours(data.clone())["loss"], base(data.clone())["loss"])  # priority weights used alike
    assert ours.delay_value is False and ours.action_space == "categorical"
    assert {("next", "reward"), ("next", "done"), "action", "observation"} <= set(ours.in_keys)


def test_monte_carlo_estimator_forward_writes_returns_and_masked_target():
    from torchrl_lp.objectives import MonteCarloReturnEstimator

    td = TensorDict(
        {
            "next": {"reward": torch.tensor([[0.0], [1.0], [1.0]]), "done": torch.tensor([[False], [True], [True]])},
            "loop_mask": torch.tensor([[False], [True], [True]]),
        },
        [3],
    )
    out = MonteCarloReturnEstimator(gamma=0.5)(td)
    assert out is td
    assert td["return_to_go"].squeeze(-1).tolist() == [0.5, 1.0, 1.0]
    assert td["value_target"].squeeze(-1).tolist() == [0.0, 1.0, 1.0]


def test_loop_mask_errors_name_the_shapes_dtype_and_values():
    from torchrl_lp.objectives import get_loop_mask

    like = torch.zeros(3, 1)
    td = TensorDict({"m": torch.ones(3, dtype=torch.bool)}, [3])
    with pytest.raises(ValueError, match=re.escape("'m' must have shape (3, 1) ([*batch, 1]), got (3,).")):
        get_loop_mask(td, "m", like=like)
    td["m"] = torch.ones(3, 1, dtype=torch.int64)
    with pytest.raises(ValueError, match=re.escape("bool or floating point, got dtype torch.int64.")):
        get_loop_mask(td, "m", like=like)
    td["m"] = torch.tensor([[0.5], [-0.25], [1.5]])
    with pytest.raises(ValueError, match=re.escape("values in [0, 1], got values from -0.25 to 1.5.")):
        get_loop_mask(td, "m", like=like)
    td["m"] = torch.tensor([[True], [False], [True]])
    mask = get_loop_mask(td, "m", like=like.double())
    assert mask.dtype == torch.float64 and mask.squeeze(-1).tolist() == [1.0, 0.0, 1.0]


def test_td0_estimator_defaults_and_passes_options_to_torchrl():
    from torchrl_lp.objectives import LoopPenaltyTD0Estimator

    assert float(LoopPenaltyTD0Estimator(value_network=None).gamma) == 1.0
    assert LoopPenaltyTD0Estimator(value_network=None, average_rewards=True).average_rewards is True
    with pytest.raises(ValueError, match=r"gamma must lie in \(0, 1\], got 1.5\."):
        LoopPenaltyTD0Estimator(gamma=1.5, value_network=None)


@pytest.mark.parametrize("loss_class", [DQNLPLoss, MCLPLoss])
def test_priority_weights_are_used_by_default_and_off_on_request(loss_class):
    generator = torch.Generator().manual_seed(13)
    data = mc_batch(generator).reshape(-1)
    actor, _ = q_table_actor(generator)
    kwargs = {"delay_value": False} if loss_class is DQNLPLoss else {}
    plain = loss_class(copy.deepcopy(actor), **kwargs)(data.clone())["loss"]
    weighted = data.clone()
    weighted["priority_weight"] = torch.rand(data.shape, generator=generator)
    assert not torch.allclose(loss_class(copy.deepcopy(actor), **kwargs)(weighted.clone())["loss"], plain)
    off = loss_class(copy.deepcopy(actor), use_prioritized_weights=False, **kwargs)(weighted.clone())["loss"]
    torch.testing.assert_close(off, plain)


def test_other_estimators_get_their_hyperparameters_without_loop_penalty():
    actor, _ = q_table_actor()
    loss = DQNLPLoss(actor, loop_penalty=False)
    loss.make_value_estimator(ValueEstimators.TD1, gamma=0.5)
    assert float(loss.value_estimator.gamma) == 0.5


# ------------------------------------------------------------------------------------------ found by mutation testing


@pytest.mark.parametrize("loss_class", [DQNLPLoss, MCLPLoss])
def test_action_space_reaches_torchrl_for_a_value_network_without_a_spec(loss_class):
    """A Q network composed by hand (no ``spec`` to infer the action space from) works with ``action_space=``."""
    from tensordict.nn import TensorDictModule, TensorDictSequential
    from torchrl.modules import QValueModule

    def network():
        table = TensorDictModule(
            QTable(num_states=N_STATES, num_actions=N_ACTIONS), in_keys=["observation"], out_keys=["action_value"]
        )
        return TensorDictSequential(table, QValueModule(action_space="categorical"))

    with pytest.raises(ValueError, match="action space could not be retrieved"):
        loss_class(network())
    loss = loss_class(network(), action_space="categorical")
    episode = random_episode(torch.Generator().manual_seed(0), length=5)
    assert loss.action_space == "categorical" and loss(episode)["loss"].isfinite()


def test_undiscounted_returns_are_the_episode_sums_rounded_once():
    """gamma = 1: each return is the float64 sum of its episode's remaining rewards, rounded once to the reward dtype
    (TorchRL's float32 convolution, reward2go, is off by up to a few ulps on real-valued rewards)."""
    reward = torch.rand(1, 300, 1, generator=torch.Generator().manual_seed(0))
    done = torch.zeros(1, 300, 1, dtype=torch.bool)
    done[0, [149, 299]] = True
    halves = reward.double().split(150, dim=1)
    expected = torch.cat([half.flip(1).cumsum(1).flip(1) for half in halves], 1).float()
    assert torch.equal(monte_carlo_returns(reward, done), expected)


def test_monte_carlo_returns_stay_on_the_inputs_device_whatever_the_default_device():
    """The meta device stands in for a second device (``torch.set_default_device("cuda")`` with CPU data)."""
    reward, done = torch.tensor([[0.0], [1.0], [1.0]]), torch.tensor([[False], [True], [True]])
    with torch.device("meta"):
        returns = monte_carlo_returns(reward, done)
    assert returns.device.type == "cpu" and returns.squeeze(-1).tolist() == [1.0, 1.0, 1.0]


# ------------------------------------------------------------------------------------- the losses as siblings (#27)


def test_mc_lp_is_a_sibling_of_dqn_lp_not_a_subclass():
    from torchrl_lp.objectives import QValueLPLoss

    actor, _ = q_table_actor()
    mc, dqn = MCLPLoss(copy.deepcopy(actor)), DQNLPLoss(copy.deepcopy(actor))
    assert not isinstance(mc, DQNLPLoss) and not isinstance(dqn, MCLPLoss)
    assert isinstance(mc, QValueLPLoss) and isinstance(dqn, QValueLPLoss)
    assert MCLPLoss.__mro__[1] is QValueLPLoss and DQNLPLoss.__mro__[1] is QValueLPLoss


def loss_of_each_kind():
    actor, _ = q_table_actor()
    ppo_actor, ppo_critic, _ = ppo_setup()
    return [
        DQNLPLoss(copy.deepcopy(actor)),
        MCLPLoss(copy.deepcopy(actor)),
        ClipPPOLPLoss(ppo_actor, ppo_critic, **PPO_KWARGS),
    ]


@pytest.mark.parametrize("index", [0, 1, 2], ids=["DQNLPLoss", "MCLPLoss", "ClipPPOLPLoss"])
def test_each_loss_gets_its_loop_penalty_plumbing_from_the_mixin(index):
    from dataclasses import fields

    from torchrl_lp.objectives import LoopMaskKeys, LoopPenaltyLossMixin

    loss = loss_of_each_kind()[index]
    assert isinstance(loss, LoopPenaltyLossMixin) and issubclass(loss._AcceptedKeys, LoopMaskKeys)
    # The loop_mask entry is the mixin's (no loss redeclares it), and so are the mask's reading and the pass-through.
    for keys in loss._AcceptedKeys.__mro__:
        if keys is not LoopMaskKeys:
            assert "loop_mask" not in vars(keys).get("__annotations__", {}), f"{keys.__qualname__} redeclares loop_mask"
    assert {f.name: f.default for f in fields(loss._AcceptedKeys)}["loop_mask"] == "loop_mask"
    own = ("loop_mask", "loop_penalised") + (() if isinstance(loss, MCLPLoss) else ("_set_in_keys",))  # MC drops keys
    for cls in type(loss).__mro__[: type(loss).__mro__.index(LoopPenaltyLossMixin)]:
        for name in own:
            assert name not in vars(cls), f"{cls.__name__} redefines the mixin's {name}"
    assert loss.loop_penalty is True and "loop_mask" in loss.in_keys
    loss.set_keys(loop_mask=("lp", "phi"))
    assert ("lp", "phi") in loss.in_keys and "loop_mask" not in loss.in_keys
    estimator = loss._value_estimator
    if estimator is not None and hasattr(estimator, "loop_mask_key"):  # the LP estimators follow the loss's key
        assert estimator.loop_mask_key == ("lp", "phi")


def test_the_mixin_passes_values_through_without_the_loop_penalty():
    actor, _ = q_table_actor()
    loss = DQNLPLoss(actor, loop_penalty=False)
    empty = TensorDict({}, [2])  # no mask: without the Loop Penalty it is never read
    value = torch.ones(2, 1)
    assert loss.loop_penalised(value, empty) is value and "loop_mask" not in loss.in_keys
    on = DQNLPLoss(copy.deepcopy(actor))
    masked = on.loop_penalised(value, TensorDict({"loop_mask": torch.tensor([[True], [False]])}, [2]))
    assert masked.squeeze(-1).tolist() == [1.0, 0.0]
    with pytest.raises(KeyError, match="'loop_mask'"):
        on.loop_penalised(value, empty)

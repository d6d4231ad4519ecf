"""The seed-batched tabular engine: hand-computed updates, the recipe path's learner, brute-force masks, the oracle,
and seeds that run the same alone or in a batch."""

import pytest
import torch
from tensordict import TensorDict

from torchrl_lp.analysis import evaluate_policy
from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT, LEFT, RIGHT
from torchrl_lp.mdp.finite_mdp import FiniteMDP
from torchrl_lp.tabular import (
    EpisodeBatch,
    TabularConfig,
    evaluate_sampled,
    exact_greedy_success,
    loop_masks,
    mix64,
    sample_episodes,
    shaped_rewards,
    train_seeds,
    train_slots,
    uniforms,
    update_tables,
)
from torchrl_lp.training.algorithms import ValueLearner
from torchrl_lp.training.configs import AlgoConfig, make_algo_config
from torchrl_lp.training.tasks import make_task
from torchrl_lp.training.variants import apply_variants, episode_shaping
from torchrl_lp.transforms import ExactMatch, LoopMaskTransform

CLIFF = FiniteMDP.from_cliff(DEFAULT_LAYOUT, p_slip=0.1, max_steps=30)
LINE = FiniteMDP.from_cliff("S.G", p_slip=0.0, max_steps=6)  # cells 0 (S), 1 (.), 2 (G)


def splitmix64_reference(x: int) -> int:
    """SplitMix64's output function in Python integers (arbitrary precision, masked to 64 bits)."""
    mask = (1 << 64) - 1
    z = (x + 0x9E3779B97F4A7C15) & mask
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
    return z ^ (z >> 31)


def test_mix64_is_splitmix64():
    values = torch.randint(-(2**62), 2**62, (300,), generator=torch.Generator().manual_seed(0))
    got = [v & ((1 << 64) - 1) for v in mix64(values).tolist()]
    assert got == [splitmix64_reference(v & ((1 << 64) - 1)) for v in values.tolist()]


def test_uniforms_are_uniform_and_depend_on_counters_only():
    u = uniforms(torch.arange(4).view(-1, 1), 7, torch.arange(5000))
    assert u.dtype == torch.float64 and bool(((u >= 0) & (u < 1)).all())
    assert abs(u.mean().item() - 0.5) < 0.01 and abs(u.var().item() - 1 / 12) < 0.005
    assert torch.equal(uniforms(2, 7, torch.arange(5000)), u[2])
    assert not torch.equal(u[0], u[1])


def line_episode(q_right_from_1: float) -> tuple[EpisodeBatch, torch.Tensor]:
    """S -R-> . -L-> S -R-> . -R-> G, and a table with Q(1, right) preset."""
    states = torch.tensor([[[0, 1, 0, 1]]])
    actions = torch.tensor([[[RIGHT, LEFT, RIGHT, RIGHT]]])
    next_states = torch.tensor([[[1, 0, 1, 2]]])
    goal = torch.tensor([[[False, False, False, True]]])
    batch = EpisodeBatch(
        states=states,
        actions=actions,
        next_states=next_states,
        success=goal,
        terminated=goal,
        valid=torch.ones_like(goal),
        greedy=torch.ones_like(goal),
        max_steps=LINE.max_steps,
    )
    q = torch.zeros(1, 1, 3, 4, dtype=torch.float64)
    q[0, 0, 1, RIGHT] = q_right_from_1
    return batch, q


@pytest.mark.parametrize(
    ("loop_penalty", "update", "expected"),
    [
        # Q(0,R): 0 -> 0.5 (y = 1) -> 0.75 (y = 1); Q(1,L): y = max Q(0) = 0.5 -> 0.25; Q(1,R): y = 1 -> 1.
        (False, "sequential", {(0, RIGHT): 0.75, (1, LEFT): 0.25, (1, RIGHT): 1.0}),
        # phi = [1, 0, 0, 1]: Q(0,R): 0.5, then y = 0 -> 0.25; Q(1,L): y = 0 -> 0.
        (True, "sequential", {(0, RIGHT): 0.25, (1, LEFT): 0.0, (1, RIGHT): 1.0}),
        # Targets from the table before the episode: (0,R) twice with y = 1: mean error 1 -> 0.5; (1,L): y = 0.
        (False, "episode_mean", {(0, RIGHT): 0.5, (1, LEFT): 0.0, (1, RIGHT): 1.0}),
        # (0,R): targets 1 (phi 1) and 0 (phi 0): mean error 0.5 -> 0.25.
        (True, "episode_mean", {(0, RIGHT): 0.25, (1, LEFT): 0.0, (1, RIGHT): 1.0}),
    ],
)
def test_ql_updates_match_hand_computed_episode(loop_penalty, update, expected):
    batch, q = line_episode(1.0)
    config = TabularConfig(family="ql", loop_penalty=loop_penalty, update=update, lr=0.5)
    phi = loop_masks(batch)
    assert phi[0, 0].tolist() == [True, False, False, True]
    update_tables(LINE, q, config, batch, shaped_rewards(batch), phi.to(torch.float64))
    table = {(s, a): 0.0 for s in range(3) for a in range(4)} | expected
    assert q[0, 0].tolist() == [[table[(s, a)] for a in range(4)] for s in range(3)]


def test_mc_sequential_moves_a_repeated_pair_once_per_visit():
    batch, q = line_episode(0.0)
    update_tables(
        LINE,
        q,
        TabularConfig(family="mc", update="sequential", lr=0.5),
        batch,
        shaped_rewards(batch),
        torch.ones(1, 1, 4, dtype=torch.float64),
    )
    assert q[0, 0, 0, RIGHT].item() == 0.75  # G = 1 at both visits: 0 -> 0.5 -> 0.75 (episode_mean: 0.5)


def test_time_aware_ql_does_not_bootstrap_after_the_last_step():
    mdp = FiniteMDP.from_cliff("S.G", p_slip=0.0, max_steps=2)
    states, actions, next_states = torch.tensor([[[0, 1]]]), torch.tensor([[[RIGHT, LEFT]]]), torch.tensor([[[1, 0]]])
    no = torch.zeros(1, 1, 2, dtype=torch.bool)
    batch = EpisodeBatch(
        states=states,
        actions=actions,
        next_states=next_states,
        success=no,
        terminated=no,
        valid=~no,
        greedy=~no,
        max_steps=2,
    )
    q = torch.ones(1, 2, 3, 4, dtype=torch.float64)
    update_tables(
        mdp,
        q,
        TabularConfig(family="ql", time_aware=True, lr=0.5),
        batch,
        shaped_rewards(batch),
        torch.ones(1, 1, 2, dtype=torch.float64),
    )
    assert q[0, 0, 0, RIGHT].item() == 1.0  # y = max Q(t=1, s=1) = 1
    assert q[0, 1, 1, LEFT].item() == 0.5  # truncated: y = 0, no value after step 2
    stationary = torch.ones(1, 1, 3, 4, dtype=torch.float64)
    update_tables(
        mdp,
        stationary,
        TabularConfig(family="ql", lr=0.5),
        batch,
        shaped_rewards(batch),
        torch.ones(1, 1, 2, dtype=torch.float64),
    )
    assert stationary[0, 0, 1, LEFT].item() == 1.0  # a stationary table bootstraps a truncation (TorchRL's convention)


def test_shaped_rewards_living_and_count_penalties():
    batch, _ = line_episode(0.0)
    reward = shaped_rewards(batch, living_penalty=0.01, revisit_penalty=0.1)
    # Transitions 1 and 2 enter states 0 and 1, already visited; the goal step pays the living cost only.
    assert torch.allclose(reward[0, 0], torch.tensor([-0.01, -0.11, -0.11, 0.99], dtype=torch.float64), atol=1e-15)


def brute_force_greedy_loop_mask(states, greedy):
    """phi_t = 0 iff some i < t < j has s_i == s_j and every action a_i .. a_{j-1} was greedy."""
    n = len(states)
    return [
        not any(states[i] == states[j] and all(greedy[i:j]) for i in range(t) for j in range(t + 1, n))
        for t in range(n)
    ]


def test_loop_masks_equal_brute_force(brute_force):
    q = torch.randn(3, 1, CLIFF.n_states, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(1)) * 0.01
    batch = sample_episodes(CLIFF, q, torch.tensor([0, 1, 2]), first_episode=0, num_episodes=8, epsilon=0.5)
    full, greedy_only = loop_masks(batch), loop_masks(batch, actions="greedy")
    assert (~full & batch.valid).any() and (full != greedy_only).any()  # the sample exercises both masks
    for n in range(3):
        for e in range(8):
            length = int(batch.valid[n, e].sum())
            states, greedy = batch.states[n, e, :length].tolist(), batch.greedy[n, e, :length].tolist()
            done = [False] * (length - 1) + [True]
            assert full[n, e, :length].tolist() == brute_force(states, done)
            assert greedy_only[n, e, :length].tolist() == brute_force_greedy_loop_mask(states, greedy)


def recipe_batch(batch: EpisodeBatch, task, config: AlgoConfig) -> TensorDict:
    """The engine's episodes of seed 0 as the recipe path's flat batch of whole episodes, masked and shaped by the
    recipe path's own transforms."""
    valid = batch.valid[0]
    last = batch.ends[0][valid]
    terminated = batch.terminated[0][valid]
    td = TensorDict(
        {
            "observation": batch.states[0][valid],
            "action": batch.actions[0][valid],
            "explored": ~batch.greedy[0][valid],
            "next": {
                "observation": batch.next_states[0][valid],
                "reward": batch.success[0][valid].to(torch.float64).unsqueeze(-1),
                "done": last.unsqueeze(-1),
                "terminated": terminated.unsqueeze(-1),
                "truncated": (last & ~terminated).unsqueeze(-1),
            },
        },
        batch_size=[int(valid.sum())],
    )
    return episode_shaping(task, config)(LoopMaskTransform(task.metric)(td))


# Costs and gamma exact in float32, in which TorchRL's estimators keep gamma and the reward transforms their costs
# (gamma 0.95 would differ by ~1e-9).
@pytest.mark.parametrize(
    ("family", "loop_penalty", "update", "variants"),
    [
        ("ql", False, "episode_mean", {}),
        ("ql", True, "episode_mean", {}),
        ("mc", False, "episode_mean", {}),
        ("mc", True, "episode_mean", {}),
        ("ql", True, "sequential", {}),
        ("mc", True, "sequential", {}),
        ("ql", True, "episode_mean", {"loop_mask_actions": "greedy"}),
        ("ql", False, "sequential", {"living_penalty": 0.015625, "revisit_penalty": 0.0625}),
    ],
)
def test_updates_match_the_recipe_value_learner(family, loop_penalty, update, variants):
    config = make_algo_config(family, loop_penalty=loop_penalty, gamma=0.875, lr=0.1, update=update, **variants)
    task = apply_variants(make_task("cliff", metric=ExactMatch("observation")), config)
    env = task.make_env(1, 0)
    learner = ValueLearner(task, env, config)
    learner.double()
    start = torch.rand(CLIFF.n_states, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        next(p for p in learner.parameters()).copy_(start)
    q = start.clone().view(1, 1, CLIFF.n_states, 4)
    batch = sample_episodes(CLIFF, q, torch.tensor([0]), first_episode=0, num_episodes=8, epsilon=0.5)
    episodes = recipe_batch(batch, task, config)
    ours = TabularConfig(
        family=family,
        loop_penalty=loop_penalty,
        gamma=0.875,
        lr=0.1,
        update=update,
        **{k: v for k, v in variants.items()},
    )
    phi = loop_masks(batch, actions=ours.loop_mask_actions)
    reward = shaped_rewards(batch, living_penalty=ours.living_penalty, revisit_penalty=ours.revisit_penalty)
    assert torch.equal(episodes["loop_mask"].squeeze(-1), phi[0][batch.valid[0]])
    assert torch.equal(episodes["next", "reward"].squeeze(-1), reward[0][batch.valid[0]])
    learner.update(episodes)
    update_tables(CLIFF, q, ours, batch, reward, phi.to(torch.float64))
    assert (learner.q_table() - q[0, 0]).abs().max().item() < 1e-12
    assert (q[0, 0] - start).abs().max().item() > 1e-3  # the episodes moved the table
    env.close()


def test_a_seed_runs_the_same_alone_or_in_a_batch():
    config = TabularConfig(
        family="ql",
        loop_penalty=True,
        loop_mask_actions="greedy",
        episodes=60,
        envs_per_update=3,
        revisit_penalty=0.05,
        epsilon_decay_episodes=40,
    )
    batched = train_seeds(
        CLIFF, config, [4, 9, 0], exact_success=lambda p: exact_greedy_success(CLIFF, p), curve_every=20
    )
    alone = train_seeds(CLIFF, config, [9], exact_success=lambda p: exact_greedy_success(CLIFF, p), curve_every=20)
    assert torch.equal(batched.q[1], alone.q[0]) and batched.frames[1] == alone.frames[0]
    assert [c[1][1].item() for c in batched.curve] == [c[1][0].item() for c in alone.curve]
    assert not torch.equal(batched.q[0], batched.q[1])
    sampled_batch = evaluate_sampled(CLIFF, batched.policy, batched.seeds, episodes=50)
    sampled_alone = evaluate_sampled(CLIFF, alone.policy, alone.seeds, episodes=50)
    assert sampled_batch.successes[1] == sampled_alone.successes[0]
    again = train_seeds(CLIFF, config, [9])
    assert torch.equal(again.q, alone.q)


def test_time_aware_seed_independence_and_frames():
    config = TabularConfig(
        family="mc", loop_penalty=True, time_aware=True, update="episode_mean", episodes=30, living_penalty=0.01
    )
    batched, alone = train_seeds(CLIFF, config, [1, 2]), train_seeds(CLIFF, config, [2])
    assert batched.q.shape == (2, 30, CLIFF.n_states, 4) and torch.equal(batched.q[1], alone.q[0])
    assert bool((batched.frames >= 30).all()) and bool((batched.frames <= 30 * 30).all())


def test_exact_greedy_success_matches_the_cliff_oracle():
    generator = torch.Generator().manual_seed(3)
    stationary = torch.randint(0, 4, (4, 1, CLIFF.n_states), generator=generator)
    stationary[0, 0, 12:18] = RIGHT  # the top-row-to-goal part of the safe route
    timed = torch.randint(0, 4, (2, 30, CLIFF.n_states), generator=generator)
    for policies in (stationary, timed):
        got = exact_greedy_success(CLIFF, policies)
        for n in range(policies.shape[0]):
            policy = policies[n, 0] if policies.shape[1] == 1 else policies[n]
            assert got[n].item() == pytest.approx(
                evaluate_policy(DEFAULT_LAYOUT, policy, p_slip=0.1, max_steps=30).success_rate, abs=1e-12
            )
    always_right = torch.full((1, 1, CLIFF.n_states), RIGHT)
    assert exact_greedy_success(CLIFF, always_right).item() == pytest.approx(0.9**4, abs=1e-12)


def test_sampled_evaluation_agrees_with_the_exact_success():
    policy = torch.full((1, 1, CLIFF.n_states), RIGHT)
    result = evaluate_sampled(CLIFF, policy, [5], episodes=4000)
    p = 0.9**4
    assert abs(result.successes.item() / 4000 - p) < 4 * (p * (1 - p) / 4000) ** 0.5


def test_bad_config_and_seeds_are_refused():
    with pytest.raises(ValueError, match="family"):
        TabularConfig(family="ppo")
    with pytest.raises(ValueError, match="update"):
        TabularConfig(family="ql", update="minibatch")
    with pytest.raises(ValueError, match="gamma"):
        TabularConfig(family="ql", gamma=0.0)
    with pytest.raises(ValueError, match="seeds"):
        train_seeds(CLIFF, TabularConfig(family="ql", episodes=1), [1, 1])


def test_rows_batched_together_give_each_row_its_own_run():
    base = dict(family="ql", episodes=40, envs_per_update=2)
    configs = [
        TabularConfig(**base, gamma=0.9),
        TabularConfig(**base, loop_penalty=True, loop_mask_actions="greedy", epsilon=0.1),
        TabularConfig(**base, living_penalty=0.01, revisit_penalty=0.02, lr=0.2, epsilon_decay_episodes=30),
    ]
    together = train_slots(CLIFF, configs, [3, 3, 5])
    for i, (config, seed) in enumerate(zip(configs, [3, 3, 5])):
        assert torch.equal(together.q[i], train_seeds(CLIFF, config, [seed]).q[0])
    with pytest.raises(ValueError, match="update"):
        train_slots(
            CLIFF,
            [configs[0], TabularConfig(family="ql", episodes=40, envs_per_update=2, update="episode_mean")],
            [0, 1],
        )

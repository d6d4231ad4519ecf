"""The finite-MDP model: its constructors reproduce the models they read, and bad tables get clear errors."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import pytest
import torch

from torchrl_lp.analysis import (
    FiniteMDP,
    discounted_greedy_success,
    discounted_optimal_policy,
    evaluate_policies,
    evaluate_policy,
    greedy_loop_cells,
    greedy_success,
    greedy_table_policy,
    looping_classes,
    optimal_success_rate,
    policy_transition_matrix,
    value_plateaus,
)
from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT, parse_layout, transition_probabilities

WALLED_LAYOUT = "S.#.G\n.~~~.\nCC.CC"


def dense(mdp: FiniteMDP) -> torch.Tensor:
    """``P[s, a, s']`` of the sparse table."""
    out = torch.zeros(mdp.n_states, mdp.n_actions, mdp.n_states, dtype=torch.float64)
    return out.scatter_add_(2, mdp.next_states, mdp.probs)


def two_state_fields(**changes):
    """A valid 3-state model's fields (0 -a0-> goal 2 w.p. 0.5 else stays; a1 -> failure 1), with ``changes``."""
    fields = dict(
        next_states=torch.tensor([[[2, 0], [1, 0]], [[1, 1], [1, 1]], [[2, 2], [2, 2]]]),
        probs=torch.tensor(
            [[[0.5, 0.5], [1.0, 0.0]], [[1.0, 0.0], [1.0, 0.0]], [[1.0, 0.0], [1.0, 0.0]]], dtype=torch.float64
        ),
        goal=torch.tensor([False, False, True]),
        failure=torch.tensor([False, True, False]),
        start=torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64),
        max_steps=4,
        action_mask=torch.ones(3, 2, dtype=torch.bool),
    )
    fields.update(changes)
    return fields


@pytest.mark.parametrize("layout", [DEFAULT_LAYOUT, WALLED_LAYOUT, "S~G", "S~~G\nCCCC"])
@pytest.mark.parametrize("p_slip", [0.0, 0.1, 0.35, 1.0])
def test_from_cliff_is_the_cliff_model(layout, p_slip):
    grid = parse_layout(layout)
    mdp = FiniteMDP.from_cliff(layout, p_slip=p_slip, max_steps=7)
    torch.testing.assert_close(dense(mdp), transition_probabilities(grid, p_slip=p_slip), rtol=0, atol=0)
    assert torch.equal(mdp.goal, grid.goal_mask) and torch.equal(mdp.failure, grid.cliff_mask)
    assert mdp.start[grid.start_cell] == 1.0 and mdp.start.sum() == 1.0 and mdp.max_steps == 7
    assert mdp.action_mask.all() and mdp.next_states.shape == (grid.n_cells, 4, 2)


def test_reachable_states_of_the_walled_cliff():
    reached = FiniteMDP.from_cliff(WALLED_LAYOUT, p_slip=0.1, max_steps=7).reachable()
    grid = parse_layout(WALLED_LAYOUT)
    assert not reached[grid.wall_mask].any() and reached[~grid.wall_mask].all()
    # Cliff cells are entered by moving down; the one under G is not (terminal states are entered, never left).
    assert FiniteMDP.from_cliff("S.G\nCCC", p_slip=0.0, max_steps=3).reachable().tolist() == [True] * 5 + [False]


def test_from_table_dense_and_mapping_agree():
    table = {
        0: {0: [(0.5, 2, 1.0, True), (0.5, 0, 0.0, False)], 1: [(1.0, 1)]},
        1: {0: [(1.0, 1)], 1: [(1.0, 1)]},
        2: {0: [(1.0, 2)], 1: [(1.0, 2)]},
    }
    from_mapping = FiniteMDP.from_table(table, goal=[2], failure=[1], start=0, max_steps=4)
    from_dense = FiniteMDP.from_table(
        dense(from_mapping),
        goal=torch.tensor([False, False, True]),
        failure=[1],
        start=torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64),
        max_steps=4,
    )
    reference = FiniteMDP(**two_state_fields())
    from_pair = FiniteMDP.from_table(
        (reference.next_states, reference.probs.float()), goal=[2], failure=[1], start=0, max_steps=4
    )
    for mdp in (from_mapping, from_dense, from_pair):
        torch.testing.assert_close(dense(mdp), dense(FiniteMDP(**two_state_fields())), rtol=0, atol=0)
        own = torch.arange(3).view(-1, 1, 1).expand_as(mdp.next_states)
        assert torch.equal(mdp.next_states[mdp.probs == 0], own[mdp.probs == 0])


@pytest.mark.parametrize(
    ("changes", "error", "message"),
    [
        (
            {
                "probs": torch.tensor(
                    [[[0.5, 0.4], [1.0, 0.0]], [[1.0, 0.0]] * 2, [[1.0, 0.0]] * 2], dtype=torch.float64
                )
            },
            ValueError,
            r"probs must sum to 1 over the outcomes .*\(state 0, action 0\) sums to 0.9",
        ),
        (
            {
                "probs": torch.tensor(
                    [[[1.5, -0.5], [1.0, 0.0]], [[1.0, 0.0]] * 2, [[1.0, 0.0]] * 2], dtype=torch.float64
                )
            },
            ValueError,
            r"probs must be >= 0, got -0.5 at \(state, action, outcome\) \(0, 0, 1\)",
        ),
        (
            {"next_states": torch.tensor([[[2, 3], [1, 0]], [[1, 1], [1, 1]], [[2, 2], [2, 2]]])},
            ValueError,
            r"next_states must be state indices in \[0, 3\), got 3",
        ),
        (
            {"next_states": torch.tensor([[[2, 0], [1, 2]], [[1, 1], [1, 1]], [[2, 2], [2, 2]]])},
            ValueError,
            r"probability 0 must point to its own state .*\(0, 1, 1\) points to state 2",
        ),
        (
            {"action_mask": torch.tensor([[False, False], [True, True], [True, True]])},
            ValueError,
            r"allows no action in non-terminal states \[0\]",
        ),
        ({"max_steps": 0}, ValueError, "max_steps must be an integer >= 1, got 0"),
        ({"max_steps": 2.5}, ValueError, "max_steps must be an integer >= 1, got 2.5"),
        ({"goal": torch.tensor([False, True, True])}, ValueError, r"states \[1\] are both goal and failure"),
        ({"start": torch.tensor([0.5, 0.0, 0.0], dtype=torch.float64)}, ValueError, "start must be >= 0 and sum to 1"),
        ({"start": torch.tensor([0.5, 0.5, 0.0], dtype=torch.float64)}, ValueError, r"terminal .* states \[1\]"),
        ({"probs": torch.ones(3, 2, 2)}, TypeError, "probs must be a torch.float64 tensor, got torch.float32"),
        ({"goal": [False, False, True]}, TypeError, "goal must be a torch.bool tensor, got list"),
        ({"start": torch.ones(4, dtype=torch.float64) / 4}, ValueError, r"start must have shape \[3\], got \[4\]"),
        ({"action_mask": torch.ones(3, 3, dtype=torch.bool)}, ValueError, r"action_mask must have shape \[3, 2\]"),
        (
            {"next_states": torch.zeros(3, 2, dtype=torch.long)},
            ValueError,
            r"\[n_states, n_actions, n_outcomes\].*\[3, 2\]",
        ),
    ],
)
def test_bad_model_raises(changes, error, message):
    with pytest.raises(error, match=message):
        FiniteMDP(**two_state_fields(**changes))


def test_model_is_frozen():
    mdp = FiniteMDP(**two_state_fields())
    with pytest.raises(dataclasses.FrozenInstanceError):
        mdp.max_steps = 3


def test_from_table_rejects_unreachable_goal_and_bad_tables():
    cut_off = {0: {0: [(1.0, 0)]}, 1: {0: [(1.0, 2)]}, 2: {0: [(1.0, 2)]}}
    with pytest.raises(
        ValueError, match=r"no goal state can be reached from the start distribution \(goal states: \[2\]\)"
    ):
        FiniteMDP.from_table(cut_off, goal=[2], start=0, max_steps=5)
    with pytest.raises(ValueError, match="the model has no goal state"):
        FiniteMDP.from_table(cut_off, goal=[], start=0, max_steps=5)
    with pytest.raises(ValueError, match=r"transitions\[1\]\[0\] must be a non-empty list"):
        FiniteMDP.from_table({0: {0: [(1.0, 1)]}, 1: {0: []}}, goal=[1], start=0, max_steps=5)
    with pytest.raises(ValueError, match="state 1 has actions"):
        FiniteMDP.from_table({0: {0: [(1.0, 1)], 1: [(1.0, 1)]}, 1: {0: [(1.0, 1)]}}, goal=[1], start=0, max_steps=5)
    with pytest.raises(ValueError, match=r"goal must be a bool \[2\] mask or a sequence of state indices in \[0, 2\)"):
        FiniteMDP.from_table({0: {0: [(1.0, 1)]}, 1: {0: [(1.0, 1)]}}, goal=[5], start=0, max_steps=5)
    with pytest.raises(ValueError, match=r"start must be a state index in \[0, 2\)"):
        FiniteMDP.from_table({0: {0: [(1.0, 1)]}, 1: {0: [(1.0, 1)]}}, goal=[1], start=2, max_steps=5)
    with pytest.raises(ValueError, match="transitions must be a float"):
        FiniteMDP.from_table(torch.zeros(2, 1, 3), goal=[1], start=0, max_steps=5)
    with pytest.raises(ValueError, match=r"a pair of torch.int32 \[2, 1, 1\] and torch.float64 \[2, 1, 1\] tensors"):
        FiniteMDP.from_table(
            (torch.zeros(2, 1, 1, dtype=torch.int32), torch.ones(2, 1, 1, dtype=torch.float64)),
            goal=[1],
            start=0,
            max_steps=5,
        )


# --- exact quantities on any model, against enumeration of every action/outcome sequence --------------------------


def random_model(
    seed: int, *, n_states: int = 6, n_actions: int = 3, n_outcomes: int = 2, max_steps: int = 4, masked: bool = False
):
    """A random model: state 4 goal, state 5 failure, start spread over 0..2, some actions disallowed when
    ``masked``."""
    generator = torch.Generator().manual_seed(seed)
    next_states = torch.randint(0, n_states, (n_states, n_actions, n_outcomes), generator=generator)
    probs = torch.rand(n_states, n_actions, n_outcomes, generator=generator, dtype=torch.float64)
    probs[..., 0] += 0.05  # no all-zero row
    probs = probs / probs.sum(-1, keepdim=True)
    start = torch.tensor([0.5, 0.3, 0.2, 0.0, 0.0, 0.0], dtype=torch.float64)
    action_mask = torch.ones(n_states, n_actions, dtype=torch.bool)
    if masked:
        action_mask = torch.rand(n_states, n_actions, generator=generator) < 0.6
        action_mask[:, 0] = True
    return FiniteMDP.from_table(
        _dense_from(next_states, probs),
        goal=[4],
        failure=[5],
        start=start,
        max_steps=max_steps,
        action_mask=action_mask,
    )


def _dense_from(next_states, probs):
    return torch.zeros(
        next_states.shape[0], next_states.shape[1], next_states.shape[0], dtype=torch.float64
    ).scatter_add_(2, next_states, probs)


def enumerated_success(mdp: FiniteMDP, policy=None) -> list[float]:
    """Success from each state at time 0 by walking every action/outcome sequence (no memoisation, plain Python on the
    table's lists): the best actions when ``policy`` is None, else ``policy(state, t) -> [A] action probabilities``."""
    table = [
        [list(zip(mdp.probs[s, a].tolist(), mdp.next_states[s, a].tolist())) for a in range(mdp.n_actions)]
        for s in range(mdp.n_states)
    ]
    allowed = mdp.action_mask.tolist()
    goal, failure = mdp.goal.tolist(), mdp.failure.tolist()

    def walk(state: int, t: int) -> float:
        if goal[state]:
            return 1.0
        if failure[state] or t == mdp.max_steps:
            return 0.0
        per_action = [
            sum(p * walk(nxt, t + 1) for p, nxt in table[state][a] if p > 0) if allowed[state][a] else None
            for a in range(mdp.n_actions)
        ]
        if policy is None:
            return max(v for v in per_action if v is not None)
        return sum(w * v for w, v in zip(policy(state, t), per_action) if w > 0)

    return [walk(s, 0) for s in range(mdp.n_states)]


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("masked", [False, True])
def test_optimum_matches_enumeration(seed, masked):
    mdp = random_model(seed, masked=masked)
    solution = optimal_success_rate(mdp)
    reference = enumerated_success(mdp)
    torch.testing.assert_close(solution.values[0], torch.tensor(reference, dtype=torch.float64), rtol=0, atol=1e-12)
    assert solution.success_rate == pytest.approx(sum(w * v for w, v in zip(mdp.start.tolist(), reference)), abs=1e-12)
    assert mdp.action_mask.gather(1, solution.policy[:, ~mdp.terminal].T).all()  # the optimal policy is allowed
    attained = evaluate_policy(mdp, solution.policy)
    torch.testing.assert_close(attained.values, solution.values, rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_policy_success_matches_enumeration_in_every_form(seed):
    mdp = random_model(seed)
    generator = torch.Generator().manual_seed(100 + seed)
    steps, states, actions = mdp.max_steps, mdp.n_states, mdp.n_actions
    deterministic = torch.randint(0, actions, (states,), generator=generator)
    stochastic = torch.softmax(torch.randn(states, actions, generator=generator), dim=-1)
    time_dependent = torch.randint(0, actions, (steps, states), generator=generator)
    time_stochastic = torch.softmax(torch.randn(steps, states, actions, generator=generator), dim=-1)
    one_hot = torch.nn.functional.one_hot
    cases = [
        (deterministic, lambda s, t: one_hot(deterministic[s], actions).tolist()),
        (stochastic, lambda s, t: stochastic[s].tolist()),
        (time_dependent, lambda s, t: one_hot(time_dependent[t, s], actions).tolist()),
        (time_stochastic, lambda s, t: time_stochastic[t, s].tolist()),
        (
            lambda all_states, t: time_dependent[t][all_states],
            lambda s, t: one_hot(time_dependent[t, s], actions).tolist(),
        ),
        (lambda all_states, t: time_stochastic[t], lambda s, t: time_stochastic[t, s].tolist()),
    ]
    for policy, reference_policy in cases:
        values = evaluate_policy(mdp, policy).values[0]
        torch.testing.assert_close(
            values, torch.tensor(enumerated_success(mdp, reference_policy), dtype=torch.float64), rtol=0, atol=1e-12
        )
    q_values = torch.randn(states, actions, generator=generator)
    assert greedy_success(mdp, q_values) == evaluate_policy(mdp, q_values.argmax(-1)).success_rate


@pytest.mark.parametrize("seed", range(4))
def test_many_policies_at_once_match_enumeration_and_each_policy_alone(seed):
    mdp = random_model(seed, masked=True)
    generator = torch.Generator().manual_seed(200 + seed)
    allowed = mdp.action_mask.to(torch.float64)
    for steps in (1, mdp.max_steps):
        # 5 policies of allowed actions; row t acts after t actions (one row: every time)
        policies = torch.multinomial(allowed.repeat(5 * steps, 1), 1, generator=generator).view(5, steps, mdp.n_states)
        got = evaluate_policies(mdp, policies)
        assert got.dtype == torch.float64 and got.shape == (5,)
        for n, policy in enumerate(policies):
            alone = evaluate_policy(mdp, policy[0] if steps == 1 else policy).success_rate
            assert got[n].item() == alone  # the same arithmetic, to the bit
            row = (lambda t: 0) if steps == 1 else (lambda t: t)
            reference = enumerated_success(
                mdp,
                lambda s, t, policy=policy, row=row: torch.nn.functional.one_hot(
                    policy[row(t), s], mdp.n_actions
                ).tolist(),
            )
            assert got[n].item() == pytest.approx(sum(w * v for w, v in zip(mdp.start.tolist(), reference)), abs=1e-12)


def test_many_policies_at_once_refuse_bad_policies():
    mdp = random_model(0, masked=True)
    shape = (
        r"policies must be int \[n_policies, 1, n_states\] \(stationary\) or \[n_policies, max_steps, n_states\], "
        r"with n_states=6 and max_steps=4; got dtype {} and shape {}"
    )
    for bad, dtype, got in [
        (torch.zeros(2, 6, dtype=torch.long), "torch.int64", r"\(2, 6\)"),
        (torch.zeros(2, 3, 6, dtype=torch.long), "torch.int64", r"\(2, 3, 6\)"),
        (torch.zeros(2, 1, 5, dtype=torch.long), "torch.int64", r"\(2, 1, 5\)"),
        (torch.zeros(2, 1, 6), "torch.float32", r"\(2, 1, 6\)"),
    ]:
        with pytest.raises(ValueError, match=shape.format(dtype, got)):
            evaluate_policies(mdp, bad)
    with pytest.raises(ValueError, match=r"policy actions must be in \{0, 1, 2\}, got \[3\]"):
        evaluate_policies(mdp, torch.full((2, 1, 6), 3))
    disallowed = (~mdp.action_mask & ~mdp.terminal.unsqueeze(-1)).nonzero()[0].tolist()  # a (state, action) pair
    policies = torch.zeros(2, 1, 6, dtype=torch.long)
    policies[1, 0, disallowed[0]] = disallowed[1]
    with pytest.raises(
        ValueError, match=rf"policy takes disallowed actions \(action_mask False\) in states \[{disallowed[0]}\]"
    ):
        evaluate_policies(mdp, policies)


def test_greedy_success_breaks_ties_to_the_lowest_allowed_action():
    mdp = random_model(0, masked=True)
    flat = torch.zeros(mdp.n_states, mdp.n_actions)
    assert greedy_success(mdp, flat) == evaluate_policy(mdp, torch.zeros(mdp.n_states, dtype=torch.long)).success_rate
    mask = mdp.action_mask.clone()
    mask[:, 0] = False
    mask[:, 1] = True
    masked = FiniteMDP(
        **{
            **{f: getattr(mdp, f) for f in ("next_states", "probs", "goal", "failure", "start", "max_steps")},
            "action_mask": mask,
        }
    )
    assert (
        greedy_success(masked, flat) == evaluate_policy(masked, torch.ones(mdp.n_states, dtype=torch.long)).success_rate
    )
    with pytest.raises(
        ValueError, match=r"policy takes disallowed actions \(action_mask False\) in states \[0, 1, 2, 3\]"
    ):
        evaluate_policy(masked, torch.zeros(mdp.n_states, dtype=torch.long))


@pytest.mark.parametrize("gamma", [0.5, 0.9, 0.99])
def test_discounted_optimum_solves_its_bellman_equations(gamma):
    """The values are the exact discounted value of the greedy policy (a linear solve) and no action improves on
    them."""
    mdp = random_model(3, n_states=6, max_steps=20)
    solution = discounted_optimal_policy(mdp, gamma=gamma)
    chain = policy_transition_matrix(mdp, solution.policy)
    live = ~mdp.terminal
    reward = chain[:, mdp.goal].sum(-1)
    exact = torch.linalg.solve(
        torch.eye(int(live.sum()), dtype=torch.float64) - gamma * chain[live][:, live], reward[live]
    )
    torch.testing.assert_close(solution.values[live], exact, rtol=0, atol=1e-10)
    backup = mdp.backup(mdp.goal.double() + gamma * live.double() * solution.values)
    assert (backup[live].max(-1).values - solution.values[live]).abs().max() < 1e-10
    assert discounted_greedy_success(mdp, gamma=gamma) == evaluate_policy(mdp, solution.policy).success_rate


def test_a_model_rejects_cliff_arguments():
    mdp = random_model(0)
    with pytest.raises(ValueError, match=r"a FiniteMDP carries its own dynamics and step limit.*p_slip=0.1"):
        optimal_success_rate(mdp, p_slip=0.1)
    with pytest.raises(ValueError, match=r"max_steps=5"):
        evaluate_policy(mdp, torch.zeros(6, dtype=torch.long), max_steps=5)
    with pytest.raises(ValueError, match="a callable policy maps"):
        evaluate_policy(mdp, lambda states, t: torch.zeros(3, dtype=torch.long))


def test_uniformity_on_a_model_uses_reachable_deterministic_states():
    # 0 <-> 1 deterministic loop, 2 unreachable loop, 3 goal; action 1 from 0 reaches the goal w.p. 0.5.
    table = {
        0: {0: [(1.0, 1)], 1: [(0.5, 3), (0.5, 0)]},
        1: {0: [(1.0, 0)], 1: [(1.0, 0)]},
        2: {0: [(1.0, 2)], 1: [(1.0, 2)]},
        3: {0: [(1.0, 3)], 1: [(1.0, 3)]},
    }
    mdp = FiniteMDP.from_table(table, goal=[3], start=0, max_steps=10)
    assert [c.tolist() for c in looping_classes(mdp, torch.zeros(4, dtype=torch.long))] == [[0, 1]]  # not [2]
    assert greedy_loop_cells(mdp, torch.tensor([[0.0, 1.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])).tolist() == []
    plateaus = value_plateaus(mdp, torch.tensor([[0.2, 0.1], [0.5, 0.0], [9.0, 9.0], [0.0, 0.0]]))
    assert [r.tolist() for r in plateaus.regions] == [] and plateaus.max_spread == 0.0  # state 0 has a random action
    deterministic = FiniteMDP.from_table({**table, 0: {0: [(1.0, 1)], 1: [(1.0, 3)]}}, goal=[3], start=0, max_steps=10)
    plateaus = value_plateaus(deterministic, torch.tensor([[0.2, 0.1], [0.5, 0.0], [9.0, 9.0], [0.0, 0.0]]))
    assert [r.tolist() for r in plateaus.regions] == [[0, 1]] and plateaus.max_spread == pytest.approx(0.3)


# --- gymnasium's toy-text envs ---------------------------------------------------------------------------------------


def gym_success(env, act, *, episodes: int, seed: int, success_reward: float) -> float:
    """Fraction of ``episodes`` rollouts of the real gymnasium env (its TimeLimit included) that terminate with the
    env's success reward (FrozenLake: 1 at the goal, 0 in a hole; CliffWalking: -1 at the goal, its only termination),
    acting by ``act(observation, t) -> action``."""
    successes = 0
    for episode in range(episodes):
        observation, _ = env.reset(seed=seed + episode)
        for t in range(10_000):
            observation, reward, terminated, truncated, _ = env.step(int(act(observation, t)))
            if terminated or truncated:
                successes += int(terminated and reward == success_reward)
                break
    return successes / episodes


def five_sigma(p: float, n: int) -> float:
    return 5.0 * math.sqrt(p * (1.0 - p) / n) + 1.0 / n


def test_frozenlake_models():
    for map_name, steps, goal, holes in [("4x4", 100, [15], [5, 7, 11, 12]), ("8x8", 200, [63], None)]:
        env = gym.make("FrozenLake-v1", map_name=map_name, max_episode_steps=steps)
        mdp = FiniteMDP.from_gymnasium(env)
        assert (
            mdp.n_states == mdp.start.numel() == int(map_name[0]) ** 2 and mdp.n_actions == 4 and mdp.max_steps == steps
        )
        assert mdp.goal.nonzero().flatten().tolist() == goal and mdp.start.tolist()[0] == 1.0
        desc = env.unwrapped.desc.flatten()
        assert mdp.failure.nonzero().flatten().tolist() == [i for i, c in enumerate(desc) if c == b"H"]
        if holes:
            assert mdp.failure.nonzero().flatten().tolist() == holes
        # The table's slippery moves: from the start, "down" goes left (stays), down or right with 1/3 each.
        assert sorted(zip(mdp.next_states[0, 1].tolist(), mdp.probs[0, 1].tolist()))[0][0] == 0
        torch.testing.assert_close(mdp.probs[0, 1].sum(), torch.tensor(1.0, dtype=torch.float64))
    # Not slippery: the shortest route has 6 moves.
    deterministic = gym.make("FrozenLake-v1", is_slippery=False)
    assert optimal_success_rate(FiniteMDP.from_gymnasium(deterministic, max_steps=6)).success_rate == 1.0
    assert optimal_success_rate(FiniteMDP.from_gymnasium(deterministic, max_steps=5)).success_rate == 0.0


def test_frozenlake_optimum_matches_rollouts_of_the_gymnasium_env():
    """The time-dependent optimal policy, run in gymnasium's own FrozenLake with a 12-step limit, succeeds as
    predicted."""
    env = gym.make("FrozenLake-v1", max_episode_steps=12)
    solution = optimal_success_rate(FiniteMDP.from_gymnasium(env))
    assert 0.05 < solution.success_rate < 0.95
    episodes = 3000
    measured = gym_success(env, lambda s, t: solution.policy[t, s], episodes=episodes, seed=0, success_reward=1.0)
    assert abs(measured - solution.success_rate) <= five_sigma(solution.success_rate, episodes)


def test_slippery_cliffwalking_discounted_policy_matches_rollouts():
    """CliffWalking's cliff sends back to the start (not terminal); its only termination is the goal."""
    env = gym.make("CliffWalking-v1", is_slippery=True, max_episode_steps=40)
    mdp = FiniteMDP.from_gymnasium(env)
    assert mdp.goal.nonzero().flatten().tolist() == [47] and not mdp.failure.any() and mdp.start[36] == 1.0
    policy = discounted_optimal_policy(mdp, gamma=0.9).policy
    exact = evaluate_policy(mdp, policy).success_rate
    assert 0.05 < exact < 0.95
    episodes = 2000
    measured = gym_success(env, lambda s, t: policy[s], episodes=episodes, seed=10, success_reward=-1.0)
    assert abs(measured - exact) <= five_sigma(exact, episodes)
    # Not slippery: 13 moves (up, 11 right, down) and not one fewer.
    plain = gym.make("CliffWalking-v1")
    assert optimal_success_rate(FiniteMDP.from_gymnasium(plain, max_steps=13)).success_rate == 1.0
    assert optimal_success_rate(FiniteMDP.from_gymnasium(plain, max_steps=12)).success_rate == 0.0


def test_taxi_success_is_the_delivery():
    mdp = FiniteMDP.from_gymnasium(gym.make("Taxi-v4"))
    assert mdp.n_states == 500 and mdp.n_actions == 6 and mdp.max_steps == 200 and not mdp.failure.any()
    taxi = gym.make("Taxi-v4").unwrapped
    for state in mdp.goal.nonzero().flatten().tolist():  # the passenger is at its destination
        _, _, passenger, destination = taxi.decode(state)
        assert passenger == destination
    assert optimal_success_rate(mdp).success_rate == 1.0
    # The farthest start needs pickup + dropoff + the drives: the optimum is 0 within 10 steps from some starts only.
    short = optimal_success_rate(FiniteMDP.from_gymnasium(gym.make("Taxi-v4"), max_steps=10))
    assert 0.0 < short.success_rate < 1.0


class _TableEnv(gym.Env):
    """A two-state toy-text style env: ``P`` given by the test."""

    def __init__(self, table):
        self.P = table
        self.observation_space = gym.spaces.Discrete(len(table))
        self.action_space = gym.spaces.Discrete(len(table[0]))
        self.initial_state_distrib = [1.0] + [0.0] * (len(table) - 1)


def test_from_gymnasium_bad_envs():
    with pytest.raises(
        ValueError, match="CartPoleEnv has no transition table: FiniteMDP.from_gymnasium needs env.unwrapped.P"
    ):
        FiniteMDP.from_gymnasium(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match=r"CliffWalkingEnv has no step limit .*pass max_steps="):
        FiniteMDP.from_gymnasium(gym.make("CliffWalking-v1").unwrapped)
    with pytest.raises(
        ValueError, match=r"FrozenLakeEnv: no goal can be reached: no transition reachable from the start ends"
    ):
        FiniteMDP.from_gymnasium(gym.make("FrozenLake-v1", desc=["SH", "HG"]))
    with pytest.raises(
        ValueError, match=r"no goal state can be reached from the start distribution \(goal states: \[3\]\)"
    ):
        FiniteMDP.from_gymnasium(gym.make("FrozenLake-v1", desc=["SH", "HG"]), goal_states=[3])
    with pytest.raises(ValueError, match="max_steps must be an integer >= 1, got 0"):
        FiniteMDP.from_gymnasium(gym.make("FrozenLake-v1"), max_steps=0)
    mixed = {
        0: {0: [(0.5, 1, 1.0, True), (0.5, 2, 0.0, False)]},
        1: {0: [(1.0, 1, 0.0, True)]},
        2: {0: [(1.0, 1, 0.0, False)]},
    }
    with pytest.raises(
        ValueError, match="state 1 is entered both by transitions that end the episode and by ones that do not"
    ):
        FiniteMDP.from_gymnasium(_TableEnv(mixed), max_steps=3)
    # Choosing the goal states resolves it: entering 1 is success however it is entered.
    chosen = FiniteMDP.from_gymnasium(_TableEnv(mixed), max_steps=3, goal_states=[1])
    assert optimal_success_rate(chosen).success_rate == 1.0
    outcomes = {
        0: {0: [(0.5, 1, 1.0, True), (0.5, 2, 0.0, False)]},
        1: {0: [(1.0, 1, 0.0, True)]},
        2: {0: [(1.0, 1, 0.0, True)]},
    }
    with pytest.raises(
        ValueError,
        match=r"state 1 is entered by successful and unsuccessful terminating transitions \(rewards \[0.0, 1.0\]\)",
    ):
        FiniteMDP.from_gymnasium(_TableEnv(outcomes), max_steps=3)


def test_time_indexed_q_table_acts_by_steps_left():
    """A table with a row per (state, steps left), as TimeIndexedState numbers them, acts by its row of the moment."""
    mdp = random_model(2, max_steps=4)
    generator = torch.Generator().manual_seed(7)
    table = torch.randn(mdp.n_states * (mdp.max_steps + 1), mdp.n_actions, generator=generator)
    expected = torch.tensor(
        [
            [int(table[s * (mdp.max_steps + 1) + (mdp.max_steps - t)].argmax()) for s in range(mdp.n_states)]
            for t in range(mdp.max_steps)
        ]
    )
    assert torch.equal(greedy_table_policy(mdp, table), expected)
    assert greedy_success(mdp, table) == evaluate_policy(mdp, expected).success_rate
    with pytest.raises(
        ValueError,
        match=r"\[n_cells, 3\] = \[6, 3\] or, time-indexed, \[n_cells \* \(max_steps \+ 1\), 3\] = \[30, 3\]; "
        r"got \(7, 3\)",
    ):
        greedy_success(mdp, torch.zeros(7, 3))

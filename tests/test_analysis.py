"""The exact success oracle, policy evaluation, discounted optimum, uniformity tools and plots of the slip
cliff-walk."""

from __future__ import annotations

import functools
import math

import matplotlib.image
import pytest
import torch
from test_cliff_env import reference_transitions
from torchrl.envs.utils import step_mdp

from torchrl_lp.analysis import (
    bellman_nullspace,
    closed_classes,
    communicating_classes,
    discounted_optimal_policy,
    epsilon_greedy_policy,
    evaluate_policy,
    greedy_loop_cells,
    greedy_policy,
    looping_classes,
    optimal_success_rate,
    policy_transition_matrix,
    value_plateaus,
)
from torchrl_lp.envs import DEFAULT_LAYOUT, SlipCliffEnv
from torchrl_lp.mdp.cliff_layout import DOWN, LEFT, RIGHT, UP, parse_layout, transition_probabilities
from torchrl_lp.plotting.grid import plot_trajectories, plot_value_heatmap

ONLY_SLIP_ROUTE = "S~~G\nCCCC"  # every route acts from two slip cells: optimum (1 - p_slip)^2
WALLED_LAYOUT = """
    S.#.G
    .~~~.
    CC.CC
"""
CYCLE_LAYOUT = "S~\n..\nG."  # cells 0 1 / 2 3 / 4 5


def brute_force_success(layout, p_slip, max_steps, policy=None):
    """Success probability from every live cell at time 0 by plain recursion over the written rules: the optimum
    (``policy=None``) or that of ``policy(cell, t) -> [4] action probabilities``."""
    grid = parse_layout(layout)
    table = reference_transitions(list(grid.rows), p_slip)
    goal = set(grid.goal_mask.nonzero().flatten().tolist())

    @functools.cache
    def value(cell: int, t: int) -> float:
        if cell in goal:
            return 1.0
        if (cell, 0) not in table or t == max_steps:
            return 0.0
        action_values = [sum(p * value(nxt, t + 1) for nxt, p in table[(cell, a)].items()) for a in range(4)]
        if policy is None:
            return max(action_values)
        return sum(w * v for w, v in zip(policy(cell, t), action_values))

    return {cell: value(cell, 0) for cell in range(grid.n_cells) if (cell, 0) in table}


def monte_carlo_success(layout, action_fn, *, p_slip, max_steps, episodes, seed):
    """Fraction of ``episodes`` env rollouts that reach G, acting by
    ``action_fn(observation, step_count) -> action``."""
    env = SlipCliffEnv(layout, p_slip=p_slip, max_steps=max_steps, batch_size=[episodes], seed=seed)
    td = env.reset()
    finished = torch.zeros(episodes, dtype=torch.bool)
    succeeded = torch.zeros(episodes, dtype=torch.bool)
    for _ in range(max_steps):
        td = env.step(td.set("action", action_fn(td["observation"], td["step_count"].squeeze(-1))))
        succeeded |= td["next", "success"].squeeze(-1) & ~finished
        finished |= td["next", "done"].squeeze(-1)
        td = step_mdp(td)
    assert finished.all()
    return succeeded.double().mean().item()


def five_sigma(p: float, n: int) -> float:
    """Binomial 5-sigma half-width (two-sided false-alarm probability < 1e-6), plus one count for p in {0, 1}."""
    return 5.0 * math.sqrt(p * (1.0 - p) / n) + 1.0 / n


# --- the oracle -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("layout", "max_steps"),
    [(DEFAULT_LAYOUT, 5), (DEFAULT_LAYOUT, 8), (DEFAULT_LAYOUT, 12), (ONLY_SLIP_ROUTE, 4), (WALLED_LAYOUT, 7)],
)
@pytest.mark.parametrize("p_slip", [0.1, 0.35])
def test_optimal_success_matches_brute_force(layout, max_steps, p_slip):
    solution = optimal_success_rate(layout, p_slip=p_slip, max_steps=max_steps)
    reference = brute_force_success(layout, p_slip, max_steps)
    for cell, expected in reference.items():
        assert solution.values[0, cell].item() == pytest.approx(expected, abs=1e-12)
    assert solution.success_rate == pytest.approx(reference[parse_layout(layout).start_cell], abs=1e-12)
    # The returned policy attains the optimum.
    attained = evaluate_policy(layout, solution.policy, p_slip=p_slip, max_steps=max_steps)
    torch.testing.assert_close(attained.values, solution.values, rtol=0, atol=1e-12)


@pytest.mark.parametrize(("p_slip", "max_steps", "expected"), [(0.1, 3, 0.81), (0.1, 2, 0.0), (0.4, 9, 0.36)])
def test_only_slip_route_closed_form(p_slip, max_steps, expected):
    assert optimal_success_rate(ONLY_SLIP_ROUTE, p_slip=p_slip, max_steps=max_steps).success_rate == pytest.approx(
        expected, abs=1e-12
    )


def test_default_layout_optimum_and_short_horizons():
    assert optimal_success_rate(DEFAULT_LAYOUT, p_slip=0.1, max_steps=30).success_rate == pytest.approx(1.0, abs=1e-12)
    assert optimal_success_rate(DEFAULT_LAYOUT, p_slip=0.1, max_steps=9).success_rate == pytest.approx(1.0, abs=1e-12)
    assert optimal_success_rate(DEFAULT_LAYOUT, p_slip=0.1, max_steps=5).success_rate == pytest.approx(0.9**4)
    assert optimal_success_rate(DEFAULT_LAYOUT, p_slip=0.1, max_steps=4).success_rate == 0.0


@pytest.mark.parametrize("layout", [DEFAULT_LAYOUT, WALLED_LAYOUT])
def test_evaluate_policy_matches_brute_force(layout):
    grid = parse_layout(layout)
    generator = torch.Generator().manual_seed(0)
    max_steps = 9
    stochastic = epsilon_greedy_policy(torch.rand(grid.n_cells, 4, generator=generator), epsilon=0.3)
    deterministic = torch.randint(0, 4, (grid.n_cells,), generator=generator)
    time_dependent = torch.randint(0, 4, (max_steps, grid.n_cells), generator=generator)
    time_stochastic = torch.softmax(torch.randn(max_steps, grid.n_cells, 4, generator=generator), dim=-1)
    one_hot = torch.nn.functional.one_hot
    cases = [
        (stochastic, lambda c, t: stochastic[c].tolist()),
        (deterministic, lambda c, t: one_hot(deterministic[c], 4).tolist()),
        (time_dependent, lambda c, t: one_hot(time_dependent[t, c], 4).tolist()),
        (time_stochastic, lambda c, t: time_stochastic[t, c].tolist()),
    ]
    for policy, reference_policy in cases:
        evaluation = evaluate_policy(layout, policy, p_slip=0.2, max_steps=max_steps)
        for cell, expected in brute_force_success(layout, 0.2, max_steps, reference_policy).items():
            assert evaluation.values[0, cell].item() == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    ("layout", "p_slip", "max_steps"), [(DEFAULT_LAYOUT, 0.1, 8), (ONLY_SLIP_ROUTE, 0.1, 3), (WALLED_LAYOUT, 0.3, 6)]
)
def test_optimal_policy_success_matches_env_rollouts(layout, p_slip, max_steps):
    """The oracle's optimal policy, run in the batched env for 20000 episodes, succeeds as predicted (5-sigma bound).
    All three optima are below 1."""
    solution = optimal_success_rate(layout, p_slip=p_slip, max_steps=max_steps)
    assert 0.0 < solution.success_rate < 1.0
    episodes = 20_000
    measured = monte_carlo_success(
        layout, lambda cell, t: solution.policy[t, cell], p_slip=p_slip, max_steps=max_steps, episodes=episodes, seed=1
    )
    assert abs(measured - solution.success_rate) <= five_sigma(solution.success_rate, episodes)


def test_epsilon_greedy_success_matches_env_rollouts():
    q_values = discounted_optimal_policy(DEFAULT_LAYOUT, p_slip=0.1, gamma=0.9).q_values
    policy = epsilon_greedy_policy(q_values, epsilon=0.2)
    exact = evaluate_policy(DEFAULT_LAYOUT, policy, p_slip=0.1, max_steps=30).success_rate
    generator = torch.Generator().manual_seed(2)
    episodes = 20_000
    measured = monte_carlo_success(
        DEFAULT_LAYOUT,
        lambda cell, t: torch.multinomial(policy[cell], 1, generator=generator).squeeze(-1),
        p_slip=0.1,
        max_steps=30,
        episodes=episodes,
        seed=3,
    )
    assert abs(measured - exact) <= five_sigma(exact, episodes)


@pytest.mark.parametrize(
    ("gamma", "expected"), [(0.6, 0.6561), (0.7, 0.6561), (0.8, 0.6561), (0.9, 0.9373), (0.95, 0.9508), (0.99, 1.0)]
)
def test_discounted_optimal_policy_reproduces_note_figures(gamma, expected):
    solution = discounted_optimal_policy(DEFAULT_LAYOUT, p_slip=0.1, gamma=gamma)
    success = evaluate_policy(DEFAULT_LAYOUT, solution.policy, p_slip=0.1, max_steps=30).success_rate
    assert round(success, 4) == expected


@pytest.mark.parametrize("gamma", [0.6, 0.9, 0.99])
def test_discounted_values_solve_the_linear_bellman_equation_of_their_policy(gamma):
    """Value iteration's values equal the exact discounted value of its greedy policy (a linear solve) and no action
    improves on them (Bellman optimality)."""
    grid = parse_layout(DEFAULT_LAYOUT)
    solution = discounted_optimal_policy(grid, p_slip=0.1, gamma=gamma)
    chain = policy_transition_matrix(grid, solution.policy, p_slip=0.1)
    live = ~(grid.terminal_mask | grid.wall_mask)
    reward = chain[:, grid.goal_mask].sum(-1)
    block = chain[live][:, live]
    exact = torch.linalg.solve(torch.eye(int(live.sum()), dtype=torch.float64) - gamma * block, reward[live])
    torch.testing.assert_close(solution.values[live], exact, rtol=0, atol=1e-10)
    probs = transition_probabilities(grid, p_slip=0.1)
    backup = probs @ (grid.goal_mask.double() + gamma * (~grid.terminal_mask).double() * solution.values)
    assert (backup[live].max(-1).values - solution.values[live]).abs().max() < 1e-10


def test_gamma_one_values_form_a_plateau_and_the_greedy_policy_loops():
    grid = parse_layout(DEFAULT_LAYOUT)
    solution = discounted_optimal_policy(grid, p_slip=0.1, gamma=1.0)
    assert (solution.values[grid.free_mask] - 1.0).abs().max() < 1e-12
    assert value_plateaus(grid, solution.q_values).max_spread < 1e-12
    assert greedy_loop_cells(grid, solution.q_values, p_slip=0.1).tolist() == [0, 1, 2, 3, 4, 5]
    assert evaluate_policy(grid, solution.policy, p_slip=0.1, max_steps=30).success_rate == 0.0
    discounted = discounted_optimal_policy(grid, p_slip=0.1, gamma=0.9)
    free_values = discounted.values[grid.free_mask]
    assert value_plateaus(grid, discounted.q_values).max_spread == pytest.approx(
        (free_values.max() - free_values.min()).item()
    )
    assert value_plateaus(grid, discounted.q_values).max_spread > 0.4
    assert greedy_loop_cells(grid, discounted.q_values, p_slip=0.1).numel() == 0


def test_greedy_and_epsilon_greedy_policies():
    q = torch.tensor([[0.0, 2.0, 2.0, 1.0], [3.0, 0.0, 0.0, 0.0], [0.0, 1.0, 1.0 + 1e-12, 0.0]], dtype=torch.float64)
    assert greedy_policy(q).tolist() == [1, 0, 2]
    assert greedy_policy(q, atol=1e-9).tolist() == [1, 0, 1]
    probs = epsilon_greedy_policy(q, epsilon=0.4)
    torch.testing.assert_close(probs[0], torch.tensor([0.1, 0.7, 0.1, 0.1], dtype=torch.float64))
    torch.testing.assert_close(probs.sum(-1), torch.ones(3, dtype=torch.float64))


# --- uniformity on a hand-checkable chain -----------------------------------------------------------------------


def cycle_policy() -> torch.Tensor:
    """On CYCLE_LAYOUT: 0 -down-> 2 -right-> 3 -up-> 1 -left-> 0 (1 is a slip cell: slipping goes down to 3);
    5 -up-> 3."""
    policy = torch.full((6,), UP)
    policy[0], policy[2], policy[3], policy[1], policy[5] = DOWN, RIGHT, UP, LEFT, UP
    return policy


def test_policy_transition_matrix_by_hand():
    chain = policy_transition_matrix(CYCLE_LAYOUT, cycle_policy(), p_slip=0.5)
    expected = torch.zeros(6, 6, dtype=torch.float64)
    expected[0, 2] = expected[2, 3] = expected[3, 1] = expected[5, 3] = expected[4, 4] = 1.0
    expected[1, 0] = expected[1, 3] = 0.5
    torch.testing.assert_close(chain, expected, rtol=0, atol=0)


def test_ergodic_set_and_bellman_solution_space_by_hand():
    chain = policy_transition_matrix(CYCLE_LAYOUT, cycle_policy(), p_slip=0.5)
    assert [c.tolist() for c in communicating_classes(chain)] == [[0, 1, 2, 3], [4], [5]]
    assert [c.tolist() for c in closed_classes(chain)] == [[0, 1, 2, 3], [4]]
    (ergodic,) = looping_classes(CYCLE_LAYOUT, cycle_policy(), p_slip=0.5)
    assert ergodic.tolist() == [0, 1, 2, 3]
    # gamma = 1: a one-dimensional solution space, the constants; every constant is a fixed point of V = P_ee V.
    basis = bellman_nullspace(chain, ergodic, gamma=1.0)
    assert basis.shape == (4, 1)
    torch.testing.assert_close(basis[:, 0], torch.full((4,), 0.5, dtype=torch.float64))
    block = chain[ergodic][:, ergodic]
    for constant in (0.3, 1.0, 7.0):
        values = torch.full((4,), constant, dtype=torch.float64)
        torch.testing.assert_close(block @ values, values)
    # gamma < 1: only V_e = 0 (I - gamma P_ee is invertible).
    for gamma in (0.5, 0.9, 0.999):
        assert bellman_nullspace(chain, ergodic, gamma=gamma).shape == (4, 0)
        assert abs(torch.linalg.det(torch.eye(4, dtype=torch.float64) - gamma * block).item()) > 1e-6


def test_policy_that_reaches_the_goal_has_no_looping_class():
    policy = torch.full((6,), DOWN)
    policy[3] = policy[5] = LEFT  # (1, 1) -> (1, 0) -> G and (2, 1) -> G
    assert looping_classes(CYCLE_LAYOUT, policy, p_slip=0.5) == []


def reference_sccs(support: torch.Tensor) -> list[list[int]]:
    """SCCs by pairwise depth-first reachability (quadratic, independent of the library's matrix squaring)."""
    n = support.shape[0]

    def reachable(start: int) -> set[int]:
        seen, stack = {start}, [start]
        while stack:
            for nxt in support[stack.pop()].nonzero().flatten().tolist():
                if nxt not in seen:
                    seen.add(nxt)
                    stack.append(nxt)
        return seen

    reach = [reachable(i) for i in range(n)]
    classes = {tuple(sorted(j for j in reach[i] if i in reach[j])) for i in range(n)}
    return sorted(list(c) for c in classes)


@pytest.mark.parametrize("seed", range(8))
def test_communicating_classes_match_reference(seed):
    generator = torch.Generator().manual_seed(seed)
    weights = torch.rand(14, 14, generator=generator) * (torch.rand(14, 14, generator=generator) < 0.12)
    found = [c.tolist() for c in communicating_classes(weights)]
    assert found == reference_sccs(weights > 0)
    support = weights > 0
    for members in closed_classes(weights):
        outside = torch.ones(14, dtype=torch.bool)
        outside[members] = False
        assert not support[members][:, outside].any()


def test_value_plateaus_per_region_by_hand():
    layout = "..#..\nS.#.G"  # free regions {0, 1, 5, 6} and {3, 4, 8}
    q = torch.zeros(10, 4)
    q[:, UP] = torch.tensor([0.5, 0.7, 0.0, 0.2, 0.9, 0.6, 0.55, 0.0, 0.4, 0.0])
    plateaus = value_plateaus(layout, q)
    assert [r.tolist() for r in plateaus.regions] == [[0, 1, 5, 6], [3, 4, 8]]
    torch.testing.assert_close(plateaus.spreads, torch.tensor([0.2, 0.7], dtype=torch.float64), atol=1e-6, rtol=0)
    assert plateaus.max_spread == pytest.approx(0.7, abs=1e-6)


def test_greedy_loop_cells_of_a_flat_table():
    assert greedy_loop_cells(DEFAULT_LAYOUT, torch.zeros(30, 4), p_slip=0.1).tolist() == [0, 1, 2, 3, 4, 5]
    q = torch.zeros(30, 4)
    q[:, RIGHT] = 1.0  # always right: every row ends in its right-most cell or G
    assert greedy_loop_cells(DEFAULT_LAYOUT, q, p_slip=0.1).tolist() == [5, 11, 17]


# --- plots --------------------------------------------------------------------------------------------------------


def test_plots_write_images(tmp_path):
    q = discounted_optimal_policy(DEFAULT_LAYOUT, p_slip=0.1, gamma=0.9).q_values
    plain = plot_value_heatmap(DEFAULT_LAYOUT, q, tmp_path / "values.png", title="gamma 0.9")
    detailed = plot_value_heatmap(DEFAULT_LAYOUT, q, tmp_path / "sub" / "q.png", show_q_values=True)
    paths = plot_trajectories(
        DEFAULT_LAYOUT, [torch.tensor([18, 19, 20, 21, 22, 23]), torch.tensor([18, 12, 13, 19, 25])], tmp_path / "t.png"
    )
    images = [matplotlib.image.imread(p) for p in (plain, detailed, paths)]
    assert all(image.ndim == 3 and image.shape[0] > 100 for image in images)
    assert images[0].shape != images[1].shape or not (images[0] == images[1]).all()
    # The same call draws the same picture (the trajectory offsets are seeded).
    again = plot_trajectories(
        DEFAULT_LAYOUT, [torch.tensor([18, 19, 20, 21, 22, 23]), torch.tensor([18, 12, 13, 19, 25])], tmp_path / "u.png"
    )
    assert (matplotlib.image.imread(again) == images[2]).all()


# --- bad input ----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("policy", "message"),
    [
        (torch.zeros(29, dtype=torch.long), "policy must be int"),
        (torch.zeros(30, 3), "policy must be int"),
        (torch.zeros(31, 30, dtype=torch.long), "policy must be int"),
        (torch.full((30,), 4), r"policy actions must be in \{0, 1, 2, 3\}, got \[4\]"),
        (torch.full((30, 4), 0.3), "sum to 1 over the last dim"),
        (torch.tensor([[1.5, -0.5, 0.0, 0.0]] * 30), "must be >= 0"),
    ],
)
def test_bad_policy_raises(policy, message):
    with pytest.raises(ValueError, match=message):
        evaluate_policy(DEFAULT_LAYOUT, policy, p_slip=0.1, max_steps=30)


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match=r"gamma must lie in \(0, 1\], got 0.0"):
        discounted_optimal_policy(DEFAULT_LAYOUT, p_slip=0.1, gamma=0.0)
    with pytest.raises(ValueError, match=r"gamma must lie in \(0, 1\], got 1.5"):
        discounted_optimal_policy(DEFAULT_LAYOUT, p_slip=0.1, gamma=1.5)
    with pytest.raises(ValueError, match="p_slip must be"):
        optimal_success_rate(DEFAULT_LAYOUT, p_slip=2.0, max_steps=30)
    with pytest.raises(ValueError, match="max_steps must be"):
        optimal_success_rate(DEFAULT_LAYOUT, p_slip=0.1, max_steps=0)
    with pytest.raises(ValueError, match="epsilon must be in"):
        epsilon_greedy_policy(torch.zeros(30, 4), epsilon=1.5)
    with pytest.raises(ValueError, match=r"q_values must have shape \[n_cells, 4\] = \[30, 4\], got \(30, 3\)"):
        value_plateaus(DEFAULT_LAYOUT, torch.zeros(30, 3))
    with pytest.raises(ValueError, match="q_values must have shape"):
        plot_value_heatmap(DEFAULT_LAYOUT, torch.zeros(4, 30), "unused.png")
    with pytest.raises(ValueError, match="trajectory 1 must be a 1-D int tensor"):
        plot_trajectories(DEFAULT_LAYOUT, [torch.tensor([18]), torch.tensor([18, 99])], "unused.png")
    with pytest.raises(ValueError, match="square"):
        communicating_classes(torch.zeros(3, 4))
    with pytest.raises(ValueError, match="distinct indices in"):
        bellman_nullspace(torch.eye(3), torch.tensor([0, 5]), gamma=1.0)

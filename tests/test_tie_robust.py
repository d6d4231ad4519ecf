"""Tie-robust exact success of a Q-table's greedy behaviour, checked against brute force on tiny MDPs: every Markov
selection of tied actions (worst, best), the history tree of uniform tie-breaking (uniform), time-indexed tables,
batches, the bad inputs, and the cliff study's tie-break artefact."""

import itertools
import json
import math

import pytest
import torch
from conftest import compose_config
from test_training import SMALL

from torchrl_lp.analysis import greedy_success, greedy_table_policy, q_table_summary, tie_robust_success
from torchrl_lp.analysis.oracle import Q_NAN_ERR, Q_TABLE_TIMED_ERR, TOLERANCE_ERR
from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT
from torchrl_lp.mdp.finite_mdp import FiniteMDP
from torchrl_lp.study.rows import ENGINE_ROW_SETS, row_name
from torchrl_lp.tabular import (
    TabularConfig,
    exact_greedy_success,
    tie_robust_greedy_success,
    time_indexed_tables,
    train_seeds,
)
from torchrl_lp.tabular.engine import TABLE_SHAPE_ERR
from torchrl_lp.training import train

# A random model: 4 states (goal 3, failure 2), 3 actions, state 1 allows only actions 0 and 2.
GENERATOR = torch.Generator().manual_seed(7)
DENSE = torch.rand(4, 3, 4, generator=GENERATOR, dtype=torch.float64)
DENSE = DENSE / DENSE.sum(-1, keepdim=True)
MASK = torch.ones(4, 3, dtype=torch.bool)
MASK[1, 1] = False
MODELS = {
    "corridor": FiniteMDP.from_cliff("S.G", p_slip=0.0, max_steps=4),
    "slip": FiniteMDP.from_cliff(["S~G", "CCC"], p_slip=0.3, max_steps=3),
    "random": FiniteMDP.from_table(DENSE, goal=[3], failure=[2], start=0, max_steps=3, action_mask=MASK),
}


def _tied(mdp, row, tolerance):
    """The tied allowed actions of one Q row (a list), by plain Python."""
    allowed = [a for a in range(mdp.n_actions) if mdp.action_mask[row[0], a]]
    best = max(float(row[1][a]) for a in allowed)
    return [a for a in allowed if float(row[1][a]) >= best - tolerance]


def _ties_at(mdp, q, tolerance):
    """``ties[t][s]``: the tied actions after ``t`` actions in state ``s``, for a time-blind or time-indexed table."""
    horizon = mdp.max_steps
    timed = q.shape[0] != mdp.n_states

    def q_row(t, s):
        return q[s * (horizon + 1) + horizon - t] if timed else q[s]

    return [[_tied(mdp, (s, q_row(t, s)), tolerance) for s in range(mdp.n_states)] for t in range(horizon)]


def _success_tree(mdp, t, s, choose):
    """The success from state ``s`` after ``t`` actions, summed over the history tree in plain Python; ``choose(t,
    s)`` gives ``[(action, probability)]``."""
    if mdp.goal[s]:
        return 1.0
    if mdp.failure[s] or t == mdp.max_steps:
        return 0.0
    total = 0.0
    for action, weight in choose(t, s):
        for k in range(mdp.next_states.shape[-1]):
            p = float(mdp.probs[s, action, k])
            if p > 0:
                total += weight * p * _success_tree(mdp, t + 1, int(mdp.next_states[s, action, k]), choose)
    return total


def _from_start(mdp, choose):
    return sum(float(mdp.start[s]) * _success_tree(mdp, 0, s, choose) for s in range(mdp.n_states) if mdp.start[s] > 0)


def _brute_force(mdp, q, tolerance):
    """(worst, best, uniform): the min / max over every Markov deterministic selection of tied actions, and uniform
    tie-breaking at every step of every history."""
    ties = _ties_at(mdp, q, tolerance)
    cells = [(t, s) for t in range(mdp.max_steps) for s in range(mdp.n_states) if not mdp.terminal[s]]
    outcomes = []
    for selection in itertools.product(*(ties[t][s] for t, s in cells)):
        chosen = dict(zip(cells, selection, strict=True))
        outcomes.append(_from_start(mdp, lambda t, s, chosen=chosen: [(chosen[t, s], 1.0)]))
    uniform = _from_start(mdp, lambda t, s: [(a, 1.0 / len(ties[t][s])) for a in ties[t][s]])
    return min(outcomes), max(outcomes), uniform


def _tied_table(mdp, rows, generator):
    """A random table with many exact and near ties: values on a coarse grid, some nudged by less than 1e-10."""
    q = torch.randint(0, 3, (rows, mdp.n_actions), generator=generator).to(torch.float64) / 2
    nudged = torch.rand(rows, mdp.n_actions, generator=generator) < 0.3
    return q - nudged * 1e-11 * torch.rand(rows, mdp.n_actions, generator=generator, dtype=torch.float64)


@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize("timed", [False, True])
def test_worst_best_and_uniform_match_brute_force(name, timed):
    mdp = MODELS[name]
    generator = torch.Generator().manual_seed(3)
    rows = mdp.n_states * (mdp.max_steps + 1) if timed else mdp.n_states
    fragile = 0
    for _ in range(6):
        q = _tied_table(mdp, rows, generator)
        for tolerance in (0.0, 1e-9):
            judged = tie_robust_success(mdp, q, tolerance=tolerance)
            worst, best, uniform = _brute_force(mdp, q, tolerance)
            assert judged.worst.item() == pytest.approx(worst, abs=1e-12)
            assert judged.best.item() == pytest.approx(best, abs=1e-12)
            assert judged.uniform.item() == pytest.approx(uniform, abs=1e-12)
            fragile += worst < best
    assert fragile > 0  # some tables' ties matter: the comparison is not only of tie-free tables


def test_tolerance_decides_which_near_ties_count():
    mdp = MODELS["corridor"]
    q = torch.zeros(3, 4, dtype=torch.float64)
    q[0, 1] = q[1, 1] = 1.0  # right, right
    q[0, 3] = 1.0 - 1e-11  # left (a self-loop at S) within 1e-9 of right, not within 0
    exact, near = tie_robust_success(mdp, q, tolerance=0.0), tie_robust_success(mdp, q)
    assert (exact.worst.item(), exact.best.item(), exact.fragile.item()) == (1.0, 1.0, False)
    assert (near.worst.item(), near.best.item(), near.fragile.item()) == (0.0, 1.0, True)
    assert near.uniform.item() == pytest.approx(1 - 0.5**3, abs=1e-15) and near.tolerance == 1e-9
    assert greedy_success(mdp, q) == 1.0  # the lowest index, right, is the exact maximum


def test_batched_tables_equal_one_by_one_bit_for_bit():
    mdp = FiniteMDP.from_cliff(DEFAULT_LAYOUT, p_slip=0.1, max_steps=12)
    generator = torch.Generator().manual_seed(11)
    for rows in (mdp.n_states, mdp.n_states * (mdp.max_steps + 1)):
        batch = torch.stack([_tied_table(mdp, rows, generator) for _ in range(6)]).view(2, 3, rows, mdp.n_actions)
        judged = tie_robust_success(mdp, batch)
        assert judged.worst.shape == (2, 3)
        for i, j in itertools.product(range(2), range(3)):
            alone = tie_robust_success(mdp, batch[i, j])
            for field in ("worst", "best", "uniform"):
                assert getattr(judged, field)[i, j].item() == getattr(alone, field).item()


@pytest.mark.parametrize("timed", [False, True])
def test_orderings_on_random_tables(timed):
    mdp = FiniteMDP.from_cliff(DEFAULT_LAYOUT, p_slip=0.1, max_steps=15)
    generator = torch.Generator().manual_seed(5)
    rows = mdp.n_states * (mdp.max_steps + 1) if timed else mdp.n_states
    tables = torch.stack([_tied_table(mdp, rows, generator) for _ in range(40)])
    judged = tie_robust_success(mdp, tables)
    lowest = torch.tensor([greedy_success(mdp, q) for q in tables], dtype=torch.float64)
    assert (judged.worst <= lowest).all() and (lowest <= judged.best).all()
    assert (judged.worst <= judged.uniform).all() and (judged.uniform <= judged.best).all()
    assert judged.fragile.sum() >= 5 and (judged.worst < judged.best).equal(judged.fragile)
    # Without near ties (tolerance 0, distinct values) every rule is the lowest-index one, to the bit.
    distinct = torch.rand(40, rows, mdp.n_actions, generator=generator, dtype=torch.float64)
    plain = tie_robust_success(mdp, distinct, tolerance=0.0)
    lowest = torch.tensor([greedy_success(mdp, q) for q in distinct], dtype=torch.float64)
    assert plain.worst.equal(lowest) and plain.best.equal(lowest) and plain.uniform.equal(lowest)


def test_a_float32_table_is_judged_in_float64():
    mdp = MODELS["corridor"]
    q = torch.zeros(3, 4)
    q[0, 1] = q[1, 1] = 1.0
    q[0, 3] = 1.0 - 2**-24  # one float32 ulp below 1: a near tie in float64, whatever float32 rounds 1 - 1e-9 to
    judged = tie_robust_success(mdp, q, tolerance=1e-7)
    assert judged.worst.dtype == torch.float64 and judged.fragile.item()
    assert not tie_robust_success(mdp, q, tolerance=1e-9).fragile.item()


@pytest.mark.parametrize("tolerance", [-1e-9, math.nan, math.inf, True, "1e-9", None])
def test_a_bad_tolerance_is_named(tolerance):
    with pytest.raises(ValueError, match="tolerance must be a finite real number >= 0") as error:
        tie_robust_success(MODELS["corridor"], torch.zeros(3, 4), tolerance=tolerance)
    assert str(error.value) == TOLERANCE_ERR.format(tolerance=tolerance)


def test_a_table_of_another_shape_or_with_nan_is_refused():
    mdp = MODELS["corridor"]
    for bad in (torch.zeros(4, 4), torch.zeros(2, 3, 3), torch.zeros(4), [[0.0] * 4] * 3):
        with pytest.raises(ValueError, match="q_values must have shape") as error:
            tie_robust_success(mdp, bad)
        shape = tuple(bad.shape) if isinstance(bad, torch.Tensor) else "list"
        assert str(error.value) == Q_TABLE_TIMED_ERR.format(n_cells=3, n_actions=4, timed_rows=15, shape=shape)
    q = torch.zeros(2, 3, 4)
    q[1, 2, 0] = q[1, 0, 3] = math.nan
    with pytest.raises(ValueError) as error:
        tie_robust_success(mdp, q)
    assert str(error.value) == Q_NAN_ERR.format(count=2, index=(1, 0, 3))


def test_the_engine_judge_is_the_oracle_per_seed():
    mdp = FiniteMDP.from_cliff(DEFAULT_LAYOUT, p_slip=0.1, max_steps=30)
    for config in (
        TabularConfig(family="ql", loop_penalty=True, episodes=150),
        TabularConfig(family="ql", time_aware=True, episodes=150),
    ):
        result = train_seeds(mdp, config, [0, 1, 2])
        judged = tie_robust_greedy_success(mdp, result.q)
        lowest = exact_greedy_success(mdp, result.policy)
        assert (judged.worst <= lowest).all() and (lowest <= judged.best).all()
        tables = time_indexed_tables(mdp, result.q) if config.time_aware else result.q[:, 0]
        for i in range(3):
            # The published layout gives back the engine's greedy policy, and the oracle's figures.
            policy = greedy_table_policy(mdp, tables[i])
            assert policy.equal(result.policy[i] if config.time_aware else result.policy[i, 0])
            alone = tie_robust_success(mdp, tables[i])
            assert (judged.worst[i].item(), judged.best[i].item(), judged.uniform[i].item()) == (
                alone.worst.item(),
                alone.best.item(),
                alone.uniform.item(),
            )
    for judge, bad in (
        (tie_robust_greedy_success, torch.zeros(2, 5, mdp.n_states, 4, dtype=torch.float64)),
        (time_indexed_tables, torch.zeros(2, 1, mdp.n_states, 4, dtype=torch.float64)),  # a time-blind table
    ):
        with pytest.raises(ValueError) as error:
            judge(mdp, bad)
        assert str(error.value) == TABLE_SHAPE_ERR.format(n=2, t=30, s=mdp.n_states, a=4, shape=tuple(bad.shape))


def test_the_recipe_path_summary_reports_the_three_figures():
    q = torch.zeros(3, 4)
    q[0, [1, 3]] = q[1, 1] = 1.0
    summary = q_table_summary("S.G", q, p_slip=0.0, max_steps=4)
    assert summary["exact_greedy_success"] == 1.0 and summary["tie_tolerance"] == 1e-9
    assert (summary["exact_greedy_success_worst"], summary["exact_greedy_success_best"]) == (0.0, 1.0)
    assert summary["exact_greedy_success_uniform"] == 0.875


@pytest.mark.parametrize("time_aware", [False, True])
def test_a_recipe_run_results_json_is_re_judged_from_its_table(time_aware, tmp_path):
    train(compose_config(*SMALL, "plots=false", "algo=ql", f"algo.time_aware={str(time_aware).lower()}"), tmp_path)
    saved = json.loads((tmp_path / "results.json").read_text())
    table = torch.tensor(saved["q_table"])  # float32, as learned: JSON keeps it exactly
    assert table.shape == ((30 * 31) if time_aware else 30, 4)
    judged = tie_robust_success(saved["layout"], table, p_slip=0.1, max_steps=30, tolerance=saved["tie_tolerance"])
    assert (judged.worst.item(), judged.best.item(), judged.uniform.item()) == (
        saved["exact_greedy_success_worst"],
        saved["exact_greedy_success_best"],
        saved["exact_greedy_success_uniform"],
    )
    assert saved["exact_greedy_success_worst"] <= saved["exact_greedy_success"] <= saved["exact_greedy_success_best"]


ROWS = {row_name(r): r for r in ENGINE_ROW_SETS["study"]((10000,), ())}

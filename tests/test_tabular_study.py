"""The study runner: one results.json-like file per (row, seed), resumable, and the same numbers as a lone run."""

import json
from pathlib import Path

import pytest
import torch

from torchrl_lp.analysis import greedy_success, tie_robust_success
from torchrl_lp.mdp.finite_mdp import FiniteMDP
from torchrl_lp.study.cliff import NO_TIE_ROBUST_ERR, format_summary, run_rows, summarise
from torchrl_lp.study.rows import ENGINE_ROW_SETS, Row, row_name, tabular_config
from torchrl_lp.tabular import TabularConfig, exact_greedy_success, tie_robust_greedy_success, train_seeds

MDP = FiniteMDP.from_cliff(["......", ".~~~~.", "S~~~~G", "CCCCCC"], p_slip=0.1, max_steps=20)
# The keys of the recipe path's results.json (training/loop.py: finish) that a tabular run has.
RESULT_KEYS = {
    "env",
    "algo",
    "gamma",
    "seed",
    "success_rate",
    "ci_low",
    "ci_high",
    "eval_episodes",
    "eval_exploration",
    "mean_episode_length",
    "risky_success_fraction",
    "train_episodes",
    "train_frames",
    "wall_time_s",
    "history",
    "exact_greedy_success",
    "exact_greedy_success_worst",
    "exact_greedy_success_best",
    "exact_greedy_success_uniform",
    "tie_tolerance",
    "q_table",
    "row",
}


def test_run_rows_writes_each_seed_once_and_matches_a_lone_run(tmp_path):
    rows = [
        Row("ql", loop_penalty=True, epsilon=0.3, episodes=120),
        Row("ql", gamma=0.9, epsilon=0.3, episodes=120),
        Row("mc", lr=0.1, update="episode_mean", epsilon=0.3, episodes=120),
    ]
    written = run_rows(MDP, rows, [0, 3], tmp_path, eval_episodes=50)
    assert (
        len(written) == 6 and run_rows(MDP, rows, [0, 3], tmp_path, eval_episodes=50) == []
    )  # resumable: nothing left
    results = json.loads((tmp_path / row_name(rows[0]) / "seed3.json").read_text())
    assert RESULT_KEYS <= set(results) and results["row"] == "ql_lp_gamma1.0_eps0.3_ep120"
    assert (
        TabularConfig(**results["config"])
        == tabular_config(rows[0])
        == TabularConfig(family="ql", loop_penalty=True, episodes=120)
    )
    alone = train_seeds(MDP, tabular_config(rows[0]), [3])
    assert results["exact_greedy_success"] == exact_greedy_success(MDP, alone.policy).item()
    assert results["train_frames"] == alone.frames.item() and results["history"][-1]["episodes"] == 120
    assert torch.tensor(results["q_table"], dtype=torch.float64).equal(alone.q[0, 0])  # full precision
    judged = tie_robust_greedy_success(MDP, alone.q)
    assert results["exact_greedy_success_worst"] == judged.worst.item() and results["tie_tolerance"] == 1e-9
    summary = summarise(tmp_path)
    assert [s["seeds"] for s in summary] == [2, 2, 2]
    assert "ql_lp_gamma1.0_eps0.3_ep120 | 2 |" in format_summary(summary)


def test_a_seed_file_re_judged_from_its_json_gives_its_figures_bit_for_bit(tmp_path):
    rows = [Row("ql", gamma=1.0, epsilon=0.3, episodes=150), Row("mc", time_aware=True, epsilon=0.3, episodes=150)]
    run_rows(MDP, rows, [0, 1, 2], tmp_path, eval_episodes=20)
    fragile = 0
    for row in rows:
        for seed in (0, 1, 2):
            results = json.loads((tmp_path / row_name(row) / f"seed{seed}.json").read_text())
            table = torch.tensor(results["q_table"], dtype=torch.float64)
            assert table.shape == ((MDP.n_states * (MDP.max_steps + 1)) if row.time_aware else MDP.n_states, 4)
            judged = tie_robust_success(MDP, table, tolerance=results["tie_tolerance"])
            assert (judged.worst.item(), judged.best.item(), judged.uniform.item()) == (
                results["exact_greedy_success_worst"],
                results["exact_greedy_success_best"],
                results["exact_greedy_success_uniform"],
            )
            assert greedy_success(MDP, table) == results["exact_greedy_success"]  # the lowest index, as sampled
            fragile += judged.fragile.item()
    assert fragile > 0  # QL at gamma 1 after 150 episodes: unvisited states tie at 0
    summary = {s["row"]: s for s in summarise(tmp_path)}
    assert summary[row_name(rows[0])]["fragile"] >= 1
    assert summary[row_name(rows[0])]["worst"] == min(
        json.loads((tmp_path / row_name(rows[0]) / f"seed{s}.json").read_text())["exact_greedy_success_worst"]
        for s in (0, 1, 2)
    )


def test_summarise_refuses_seed_files_without_the_tie_robust_figures(tmp_path):
    row = Row("ql", gamma=0.9, epsilon=0.3, episodes=20)
    run_rows(MDP, [row], [4], tmp_path, eval_episodes=10)
    path = tmp_path / row_name(row) / "seed4.json"
    results = json.loads(path.read_text())
    del results["exact_greedy_success_worst"]
    path.write_text(json.dumps(results))
    with pytest.raises(ValueError) as error:
        summarise(tmp_path)
    assert str(error.value) == NO_TIE_ROBUST_ERR.format(
        row=row_name(row), seed=4, keys=["exact_greedy_success_worst", "exact_greedy_success_best"]
    )


def test_row_sets_cover_the_issue():
    names = {row_name(r) for r in ENGINE_ROW_SETS["study"]((1000, 10000), (0.05, 0.1))}
    for budget in (1000, 10000):
        for row in (
            "ql_gamma1.0",
            "ql_gamma0.999",
            "ql_gamma0.99",
            "ql_gamma0.9",
            "ql_gamma0.6",
            "ql_lp_gamma1.0",
            "ql_time_gamma1.0",
            "ql_lp_time_gamma1.0",
            "mc_gamma1.0",
            "mc_lp_gamma1.0",
            "ql_living0.01_gamma1.0",
            "ql_revisit0.01_gamma1.0",
            "ql_lp_greedy_gamma1.0",
            "ql_lp_decay_gamma1.0",
            "ql_lp_mean_gamma1.0",
            "ql_mean_gamma0.9",
        ):
            assert f"{row}_eps0.3_ep{budget}" in names
        for epsilon in (0.05, 0.1):
            assert {
                f"{r}_gamma1.0_eps{epsilon:g}_ep{budget}" for r in ("ql_lp", "ql_lp_greedy", "ql_lp_decay", "ql_time")
            } <= names
    assert len(ENGINE_ROW_SETS["demo"]((1000,), ())) == 7


def test_engine_rows_keep_their_published_configs():
    """Every published engine row of docs/runs/cliff is a row of a row set, with the config its files hold."""
    declared = {
        row_name(r): r for name in ("study", "search") for r in ENGINE_ROW_SETS[name]((1000, 3000, 10000), (0.05, 0.1))
    }
    published = sorted(
        p for p in (Path(__file__).resolve().parents[1] / "docs" / "runs" / "cliff").glob("*_ep*") if p.is_dir()
    )
    assert len(published) > 60
    for row_dir in published:
        config = json.loads(next(row_dir.glob("seed*.json")).read_text())["config"]
        assert row_dir.name in declared, row_dir.name
        assert TabularConfig(**config) == tabular_config(declared[row_dir.name]), row_dir.name

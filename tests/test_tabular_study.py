"""The study runner: one results.json-like file per (row, seed), resumable, and the same numbers as a lone run."""

import json
from pathlib import Path

import torch

from torchrl_lp.mdp.finite_mdp import FiniteMDP
from torchrl_lp.study.cliff import format_summary, run_rows, summarise
from torchrl_lp.study.rows import ENGINE_ROW_SETS, Row, row_name, tabular_config
from torchrl_lp.tabular import TabularConfig, exact_greedy_success, train_seeds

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
    assert torch.allclose(torch.tensor(results["q_table"], dtype=torch.float64), alone.q[0, 0], atol=1e-6)
    summary = summarise(tmp_path)
    assert [s["seeds"] for s in summary] == [2, 2, 2]
    assert "ql_lp_gamma1.0_eps0.3_ep120 | 2 |" in format_summary(summary)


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

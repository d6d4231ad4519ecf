"""``recipes/reproduce.py``: named rows over seeds through hydra's joblib launcher, finished runs skipped, interrupted
ones resumed, published runs, the report and its claims rebuilt from them alone (the statistics:
tests/test_significance.py; the claims and verdicts: tests/test_claims.py)."""

import json
import shutil
from pathlib import Path

import pytest
from conftest import run_script_in_process, without_wall_time

from torchrl_lp.recipes import CONFIG_DIR
from torchrl_lp.study.claims import load_claims
from torchrl_lp.study.published import load_runs, thin_history
from torchrl_lp.study.report import STATUS_END, STATUS_START, judge_claims, status_table, write_status
from torchrl_lp.study.rows import ROW_SETS, ROWS, Row, resolve_rows, row_name, row_overrides, tabular_config
from torchrl_lp.study.sweep import plan_runs

ROOT = Path(__file__).resolve().parents[1]
REPRODUCE = ROOT / "recipes" / "reproduce.py"
TINY = ["train.episodes=16", "train.num_envs=4", "eval.final_episodes=20", "eval.final_num_envs=10", "plots=false"]


def reproduce(*args):
    """``recipes/reproduce.py *args`` in this process (it starts each run as a subprocess of ``recipes/train.py``)."""
    result = run_script_in_process(REPRODUCE, *args, cwd=ROOT)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


def test_sweep_publishes_skips_resumes_and_rebuilds_the_report_from_published_runs_alone(tmp_path):
    out, docs = tmp_path / "runs", tmp_path / "docs"
    # --jobs 1: joblib runs the seeds in the multirun's own process (no worker start-up: a faster test)
    sweep = [
        "--envs",
        "cliff",
        "--rows",
        "ql_lp_gamma1.0",
        "--seeds",
        "2",
        "--jobs",
        "1",
        "--out",
        str(out),
        "--docs",
        str(docs),
        *TINY,
    ]
    first = reproduce(*sweep)
    assert (
        "0 finished, 0 published (no run directory), 0 to resume, 0 to restart (killed before a checkpoint), 2 new"
        in first
    )
    published = sorted(docs.glob("runs/cliff/*/seed*.json"))
    assert [p.relative_to(docs / "runs").as_posix() for p in published] == [
        "cliff/ql_lp_gamma1.0/seed0.json",
        "cliff/ql_lp_gamma1.0/seed1.json",
    ]
    runs = [json.loads(p.read_text()) for p in published]
    assert {(r["algo"], r["seed"], r["train_episodes"]) for r in runs} == {("ql_lp", s, 16) for s in (0, 1)}
    report = (docs / "results.md").read_text()
    recipe_path = (docs / "results_recipe_path.md").read_text()
    for run in runs:
        assert f"{run['exact_greedy_success_worst']:.3f}" in recipe_path, "per seed: the worst-case tie-break"
    assert "### cliff: claims" in report and "QL-LP reaches a higher success rate than QL" in report
    assert "not run yet" in report, "the claims' engine rows are not in this tree"

    # An interrupted run (results.json gone, checkpoint kept) is resumed; finished ones are skipped.
    reference = json.loads((out / "cliff" / "ql_lp_gamma1.0" / "seed1" / "results.json").read_text())
    (out / "cliff" / "ql_lp_gamma1.0" / "seed1" / "results.json").unlink()
    second = reproduce(*sweep)
    assert "1 finished, 0 published (no run directory), 1 to resume, 0 to restart" in second and "resume=true" in second
    resumed = json.loads((out / "cliff" / "ql_lp_gamma1.0" / "seed1" / "results.json").read_text())
    assert without_wall_time(resumed["history"]) == without_wall_time(reference["history"])
    assert resumed["q_table"] == reference["q_table"]

    # A run killed before its first checkpoint (its config.yaml and logs only) is started again in its directory.
    for name in ("results.json", "checkpoint.pt", "checkpoint.prev.pt"):
        (out / "cliff" / "ql_lp_gamma1.0" / "seed1" / name).unlink(missing_ok=True)
    third = reproduce(*sweep)
    assert (
        "1 finished, 0 published (no run directory), 0 to resume, 1 to restart" in third and "overwrite=true" in third
    )
    restarted = json.loads((out / "cliff" / "ql_lp_gamma1.0" / "seed1" / "results.json").read_text())
    assert without_wall_time(restarted["history"]) == without_wall_time(reference["history"])
    assert (
        plan_runs("cliff", ["ql_lp_gamma1.0"], [1], out_dir=out, config_dir=CONFIG_DIR, overrides=TINY)[0].state
        == "finished"
    )

    # Another config in the same run directories is refused, never overwritten.
    with pytest.raises(ValueError, match=r"holds a run of another config \(differing keys: \['train.episodes'\]\)"):
        plan_runs(
            "cliff",
            ["ql_lp_gamma1.0"],
            [0],
            out_dir=out,
            config_dir=CONFIG_DIR,
            overrides=[*TINY, "train.episodes=32"],
        )

    # A fresh clone has the published runs and no run directories: the sweep skips them, it reruns nothing.
    shutil.rmtree(out)
    assert all(
        r["config"]["seed"] == r["seed"] and r["config"]["algo"]["name"] == "ql_lp"
        for r in (json.loads(p.read_text()) for p in published)
    )
    continued = reproduce(*sweep)
    assert (
        "0 finished, 2 published (no run directory), 0 to resume, 0 to restart (killed before a checkpoint), 0 new"
        in continued
        and "$ " not in continued
    )
    assert not out.exists()
    with pytest.raises(
        ValueError, match=r"seed0.json holds a run of another config \(differing keys: \['train.episodes'\]\)"
    ):
        plan_runs(
            "cliff",
            ["ql_lp_gamma1.0"],
            [0],
            out_dir=out,
            config_dir=CONFIG_DIR,
            overrides=[*TINY, "train.episodes=32"],
            published_root=docs / "runs",
        )
    legacy = tmp_path / "legacy" / "cliff" / "ql_lp_gamma1.0" / "seed0.json"
    legacy.parent.mkdir(parents=True)
    legacy.write_text(json.dumps({k: v for k, v in runs[0].items() if k != "config"}))
    with pytest.raises(ValueError, match=r"seed0.json holds no 'config'.*--publish-only"):
        plan_runs(
            "cliff",
            ["ql_lp_gamma1.0"],
            [0],
            out_dir=out,
            config_dir=CONFIG_DIR,
            overrides=TINY,
            published_root=tmp_path / "legacy",
        )

    # --aggregate-only reads docs/runs alone: the run directories are not needed. (The report of the last sweep, not
    # the first one's: seed 1 has run twice since, and its published wall time is the last run's.)
    again = tmp_path / "again"
    shutil.copytree(docs / "runs", again / "runs")
    reproduce("--aggregate-only", "--docs", str(again))
    assert (again / "results.md").read_text() == (docs / "results.md").read_text()  # the last sweep's report


def test_a_seed_found_under_two_roots_counts_once(tmp_path):
    for root, value in (("a", 0.25), ("b", 0.75)):
        for seed in (0, 1) if root == "a" else (1, 2):
            path = tmp_path / root / "doom" / "mc_lp" / f"seed{seed}.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps({"success_rate": value}))
    runs = load_runs(tmp_path / "a", tmp_path / "b")
    assert [(r["seed"], r["success_rate"]) for r in runs] == [(0, 0.25), (1, 0.25), (2, 0.75)]
    with pytest.raises(FileNotFoundError, match="No published runs under"):
        load_runs(tmp_path / "nothing")


def test_row_sets_name_rows_of_the_table_and_unknown_rows_are_named():
    for env, sets in ROW_SETS.items():
        for rows in sets.values():
            assert set(rows) <= set(ROWS[env])
    assert resolve_rows("grasp", ["study"])[:3] == ["ppo_gamma0.7", "ppo_gamma1.0", "ppo_lp_eq11_gamma1.0"]
    with pytest.raises(ValueError, match=r"Unknown row 'ppo_lp' for env 'grasp'"):
        resolve_rows("grasp", ["ppo_lp"])
    with pytest.raises(ValueError, match=r"No rows for env 'atari'"):
        resolve_rows("atari", ["paper"])


def test_thin_history_keeps_the_ends_and_at_most_the_points():
    history = [{"episodes": e} for e in range(1, 1001)]
    thinned = thin_history(history, points=50)
    assert len(thinned) == 50 and thinned[0] == history[0] and thinned[-1] == history[-1]
    assert thin_history(history[:10], points=50) == history[:10]


def test_status_table_goes_between_the_markers_and_nowhere_else(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"# Title\n\nintro\n\n{STATUS_START}\nold table\n{STATUS_END}\n\n## Rest\n")
    claims = load_claims()
    runs = [
        {"env": "doom", "row": row, "seed": s, "success_rate": p, "mean_episode_length": 20.0}
        for row, p in (("mc_lp_gamma1.0", 0.9), ("mc_gamma1.0", 0.5))
        for s in range(5)
    ]
    judged = [j for j in judge_claims(claims, runs) if j["claim"].id == "doom-mclp-vs-mc"]
    write_status(readme, judged, link="docs/results.md")
    write_status(readme, judged, link="docs/results.md")  # idempotent
    text = readme.read_text()
    assert (
        text
        == f"# Title\n\nintro\n\n{STATUS_START}\n{status_table(judged, 'docs/results.md')}\n{STATUS_END}\n\n## Rest\n"
    )
    assert "| At gamma 1, MC-LP reaches a higher success rate than MC | paper | doom | **holds** | 0.004 |" in text
    assert "[doom](docs/results.md#doom-claims)" in text
    (tmp_path / "plain.md").write_text("no markers\n")
    with pytest.raises(ValueError, match="has no reproduction-status block"):
        write_status(tmp_path / "plain.md", judged)


def test_every_row_is_named_by_its_declaration_and_runs_on_one_path():
    for env, rows in ROWS.items():
        for name, row in rows.items():
            assert row_name(row) == name and row.episodes is None
            assert row_overrides(env, name)[1] == f"algo={row.algo}"
    assert row_overrides("cliff", "ql_lp_decay_gamma1.0")[-1] == "algo.epsilon_decay_episodes=${train.episodes}"
    assert row_overrides("grasp", "ppo_lp_maskedcritic_gamma1.0")[-1] == "algo.mask_value_target=true"
    with pytest.raises(
        ValueError, match=r"Row 'ql_lp_gamma1.0' pins no epsilon and episodes: it runs through recipes/train.py"
    ):
        tabular_config(ROWS["cliff"]["ql_lp_gamma1.0"])
    with pytest.raises(ValueError, match=r"Row 'ppo_gamma1.0' has no tabular family"):
        tabular_config(ROWS["grasp"]["ppo_gamma1.0"])
    assert (
        tabular_config(Row("ql", loop_penalty=True, greedy_loops=True, epsilon=0.1, episodes=500)).loop_mask_actions
        == "greedy"
    )

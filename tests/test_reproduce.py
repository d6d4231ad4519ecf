"""``recipes/reproduce.py``: named rows over seeds through hydra's joblib launcher, finished runs skipped, interrupted
ones resumed, published runs, the report and its claims rebuilt from them alone; and the statistics it reports
(Student-t intervals over seeds, checked against closed forms)."""

import json
import math
import shutil
from pathlib import Path

import pytest
from conftest import run_script_in_process, without_wall_time

from torchrl_lp.evaluation import mean_interval, student_t_quantile
from torchrl_lp.recipes import CONFIG_DIR
from torchrl_lp.study.claims import CLAIMS, Claim
from torchrl_lp.study.published import load_runs, thin_history
from torchrl_lp.study.report import STATUS_END, STATUS_START, judge_claim, status_table, write_status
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
    for run in runs:
        assert f"{run['exact_greedy_success']:.3f}" in report, "per-seed values are the exact greedy success"
    assert "## cliff" in report and "QL-LP beats QL" in report and (docs / "results_cliff.png").stat().st_size > 0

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
    latest = (docs / "results.md").read_text()
    assert (again / "results.md").read_text().split("\n", 3)[3] == latest.split("\n", 3)[3]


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


def summary(name, values):
    low, high = mean_interval(values)
    return {
        "row": name,
        "mean": sum(values) / len(values),
        "low": low,
        "high": high,
        "seeds": len(values),
        "per_seed": values,
        "worst": min(values),
        "optimum": 1.0,
    }


@pytest.mark.parametrize(
    "lp, baseline, verdict",
    [
        ([0.9, 0.92, 0.94], [0.5, 0.52, 0.54], "holds"),  # intervals apart
        ([0.9, 0.5, 0.94], [0.5, 0.52, 0.54], "partly holds"),  # higher mean, overlapping intervals
        ([0.9], [0.5, 0.52], "too few seeds"),  # one seed: no interval, whichever mean is higher
        ([0.5, 0.52], [0.9], "too few seeds"),
        ([0.5, 0.52, 0.54], [0.9, 0.92, 0.94], "does not hold"),
    ],
)
def test_claim_verdicts_follow_the_stated_rule(lp, baseline, verdict):
    rows = [summary("lp", lp), summary("base", baseline), summary("other", [0.1, 0.1])]
    assert judge_claim(Claim("x", "LP wins", "lp", ("base",)), rows)["verdict"] == verdict
    assert judge_claim(Claim("x", "LP wins", "lp", ("base", "other")), rows)["verdict"] == verdict, (
        "the worst verdict of several"
    )
    assert judge_claim(Claim("x", "LP wins", "lp", ("missing",)), rows)["verdict"] == "not run yet"


def test_reaching_the_optimum_needs_every_seed_within_0_01():
    assert judge_claim(Claim("x", "opt", "lp"), [summary("lp", [1.0, 0.995])])["verdict"] == "holds"
    assert judge_claim(Claim("x", "opt", "lp"), [summary("lp", [1.0, 1.0, 0.98])])["verdict"] == "partly holds"
    assert judge_claim(Claim("x", "opt", "lp"), [summary("lp", [0.9, 0.95])])["verdict"] == "does not hold"
    assert judge_claim(Claim("x", "opt", "lp"), [summary("lp", [1.0])])["verdict"] == "too few seeds"


def test_status_table_goes_between_the_markers_and_nowhere_else(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"# Title\n\nintro\n\n{STATUS_START}\nold table\n{STATUS_END}\n\n## Rest\n")
    verdicts = [{"claim": "LP wins", "env": "doom", "verdict": "holds", "figures": "`mc_lp` 0.9"}]
    write_status(readme, verdicts, link="docs/results.md")
    write_status(readme, verdicts, link="docs/results.md")  # idempotent
    text = readme.read_text()
    assert (
        text
        == f"# Title\n\nintro\n\n{STATUS_START}\n{status_table(verdicts, 'docs/results.md')}\n{STATUS_END}\n\n## Rest\n"
    )
    assert "| LP wins | doom | holds | `mc_lp` 0.9 | [doom](docs/results.md#doom) |" in text
    (tmp_path / "plain.md").write_text("no markers\n")
    with pytest.raises(ValueError, match="has no reproduction-status block"):
        write_status(tmp_path / "plain.md", verdicts)


@pytest.mark.parametrize("p", [0.9, 0.975, 0.995])
def test_student_t_quantile_matches_the_closed_forms_of_one_and_two_degrees_of_freedom(p):
    assert student_t_quantile(p, 1) == pytest.approx(math.tan(math.pi * (p - 0.5)), rel=1e-7)  # Cauchy
    assert student_t_quantile(p, 2) == pytest.approx((2 * p - 1) / math.sqrt(2 * p * (1 - p)), rel=1e-7)


def test_student_t_quantile_tends_to_the_normal_one():
    assert student_t_quantile(0.975, 1e6) == pytest.approx(1.959964, abs=1e-5)


def test_mean_interval_covers_the_mean_at_the_nominal_rate():
    import random

    rng = random.Random(0)
    trials, covered = 4000, 0
    for _ in range(trials):
        low, high = mean_interval([rng.gauss(0.3, 0.1) for _ in range(5)])
        covered += low <= 0.3 <= high
    assert abs(covered / trials - 0.95) < 4 * math.sqrt(0.95 * 0.05 / trials)  # 4 sigma of the coverage estimate


def test_mean_interval_of_one_value_is_undefined_and_bad_confidence_is_named():
    assert all(math.isnan(v) for v in mean_interval([0.5]))
    with pytest.raises(ValueError, match=r"confidence must lie in \(0, 1\), got 1.5"):
        mean_interval([0.1, 0.2], confidence=1.5)
    with pytest.raises(ValueError, match=r"p=0.2"):
        student_t_quantile(0.2, 3)


def test_a_claim_names_its_rows_exactly():
    rows = [summary("engine_lp", [0.9, 0.95, 0.92]), summary("base", [0.5, 0.52, 0.51])]
    judged = judge_claim(Claim("x", "LP wins", "engine_lp", ("base",)), rows)
    assert judged["figures"] == "`engine_lp` 0.923 [0.861, 0.986] (3 seeds); `base` 0.510 [0.485, 0.535] (3 seeds)"
    alone = judge_claim(
        Claim("x", "LP wins", "lp", ("base",)), [summary("lp", [0.9]), summary("base", [0.5, 0.52, 0.51])]
    )
    assert alone["figures"].startswith("`lp` 0.900 (1 seed); ") and alone["verdict"] == "too few seeds"
    assert (
        judge_claim(Claim("x", "LP wins", "engine_lp", ("a", "base", "b")), rows)["figures"] == "missing rows: `a`, `b`"
    )


def test_every_claim_names_published_rows():
    for claim in CLAIMS:
        for row in (claim.row, *claim.baselines):
            assert list((ROOT / "docs" / "runs" / claim.env / row).glob("seed*.json")), (claim.text, row)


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

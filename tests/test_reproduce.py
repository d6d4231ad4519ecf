"""``recipes/reproduce.py``: hydra multiruns on the joblib launcher over (algo, gamma) rows and seeds, then one report;
and the statistics it reports (Student-t intervals over seeds, checked against closed forms)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_lp.eval import mean_interval, student_t_quantile
from torchrl_lp.training.reproduce import COMPARISONS, summarise, sweep_commands

ROOT = Path(__file__).resolve().parents[1]


def test_reproduce_runs_the_cliff_rows_over_seeds_and_writes_results_md(tmp_path):
    out, docs = tmp_path / "runs", tmp_path / "docs"
    tiny = ["train.episodes=16", "train.num_envs=4", "eval.final_episodes=20", "eval.final_num_envs=10", "plots=false"]
    result = subprocess.run([sys.executable, str(ROOT / "recipes" / "reproduce.py"), "--envs", "cliff", "--seeds", "2", "--jobs", "2",
                             "--out", str(out), "--docs", str(docs), *tiny], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-3000:]
    runs = sorted(out.glob("cliff/*/seed*/results.json"))
    assert len(runs) == 2 * len(COMPARISONS["cliff"]), "every (algo, gamma) row x every seed, through hydra's joblib launcher"
    results = [json.loads(p.read_text()) for p in runs]
    assert {(r["algo"], r["gamma"], r["seed"]) for r in results} == {(a, g, s) for a, g in COMPARISONS["cliff"] for s in (0, 1)}
    assert all(r["train_episodes"] == 16 for r in results), "the trailing overrides reached every run"
    report = (docs / "results.md").read_text()
    assert "## cliff" in report and "CPU cores" in report and "The sweep took" in report
    for row in summarise(results, "cliff"):
        per_seed = ", ".join(f"{v:.3f}" for v in row["per_seed"])
        assert per_seed in report and f"{row['success_mean']:.3f}" in report
    assert (docs / "results_cliff.png").stat().st_size > 0 and (docs / "q_values_ql_lp_gamma1.0.png").is_file()
    # --aggregate-only rebuilds the same report from the finished runs, sweep time included.
    again = subprocess.run([sys.executable, str(ROOT / "recipes" / "reproduce.py"), "--envs", "cliff", "--out", str(out), "--docs",
                            str(tmp_path / "docs2"), "--aggregate-only"], capture_output=True, text=True)
    assert again.returncode == 0, again.stderr[-3000:]
    assert (tmp_path / "docs2" / "results.md").read_text().replace("docs2", "docs") == report


def test_sweep_commands_group_rows_by_algorithm_and_pass_the_launcher():
    commands = sweep_commands("grasp", seeds=5, jobs=3, out_dir="m", train_script="t.py", launcher="submitit_slurm",
                              overrides=["hydra.launcher.partition=cpu"])
    assert [c[4:7] for c in commands] == [["env=grasp", "algo=ppo", "gamma=0.7,1.0"], ["env=grasp", "algo=ppo_lp", "gamma=1.0"]]
    assert all(c[3] == "hydra/launcher=submitit_slurm" and c[-1] == "hydra.launcher.partition=cpu" for c in commands)
    with pytest.raises(ValueError, match=r"No comparison for env 'atari'"):
        sweep_commands("atari", seeds=1, jobs=1, out_dir="m", train_script="t.py")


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

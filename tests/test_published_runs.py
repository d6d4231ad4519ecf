"""Published runs (``docs/runs/<env>/<row>/seed<k>.json``): one writer for every producer, and files that identify their
run (the recipe path's are covered by tests/test_reproduce.py; here the writer and the seed-batched cliff study)."""

import json
import subprocess
from pathlib import Path

import pytest
import torch
from conftest import run_script_in_process
from omegaconf import OmegaConf

from torchrl_lp.analysis import tie_robust_success
from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT
from torchrl_lp.study.published import PlannedRun, dense_json, load_runs, publish_run, write_published
from torchrl_lp.tabular import TabularConfig

ROOT = Path(__file__).resolve().parents[1]
HEAD = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()


def test_a_run_without_its_config_is_never_published(tmp_path):
    path = tmp_path / "cliff" / "row" / "seed0.json"
    for results in ({"seed": 0, "success_rate": 0.5}, {"seed": 0, "success_rate": 0.5, "config": None}):
        with pytest.raises(ValueError, match=r"seed0.json was not written: a published run needs its 'config'"):
            write_published(path, results)
    assert not path.parent.exists()
    run = {"seed": 0, "success_rate": 0.5, "config": {"gamma": 1.0}}
    assert write_published(path, run) == path and path.read_text() == dense_json(run)
    assert write_published(path, {**run, "success_rate": 0.75}, dumps=lambda r: json.dumps(r, indent=1)) == path
    assert json.loads(path.read_text())["success_rate"] == 0.75 and sorted(p.name for p in path.parent.iterdir()) == [
        "seed0.json"
    ]


def test_the_cliff_study_publishes_runs_that_name_their_task_and_config(tmp_path):
    out = tmp_path / "runs" / "cliff"
    command = ["--rows", "demo", "--budgets", "20", "--seeds", "2", "--only", "ql_lp", "mc_gamma", "--out", str(out)]
    result = run_script_in_process(ROOT / "recipes" / "study_cliff.py", *command, cwd=ROOT)
    assert result.returncode == 0, result.stderr[-3000:]
    runs = load_runs(tmp_path / "runs")
    assert sorted((r["row"], r["seed"]) for r in runs) == [
        (row, seed) for row in ("mc_gamma1.0_eps0.3_ep20", "ql_lp_gamma1.0_eps0.3_ep20") for seed in (0, 1)
    ]
    for run in runs:
        config = TabularConfig(**run["config"])  # the engine's whole config, as the study trained it
        assert (config.family, config.loop_penalty, config.episodes) == (
            run["row"][:2],
            run["row"].startswith("ql_lp"),
            20,
        )
        assert run["layout"] == "......\n......\n.~~~~.\nS~~~~G\nCCCCCC\n" and (run["p_slip"], run["max_steps"]) == (
            0.1,
            30,
        )
        assert run["eval_episodes"] == 1000 and run["engine"] == "torchrl_lp.tabular"
        provenance = run["provenance"]  # one per batch: a row's seeds share it
        assert provenance == next(other["provenance"] for other in runs if other["row"] == run["row"])
        assert provenance["command"] == [str(ROOT / "recipes" / "study_cliff.py"), *command]
        assert provenance["commit"] == HEAD and provenance["versions"]["torch"]


def test_a_published_tabular_run_keeps_its_whole_table_so_its_ties_can_be_judged_again(tmp_path):
    table = torch.zeros(30 * 31, 4, dtype=torch.float64)  # time-indexed: every action ties everywhere
    judged = tie_robust_success(DEFAULT_LAYOUT, table, p_slip=0.1, max_steps=30)
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "results.json").write_text(
        json.dumps({"seed": 0, "success_rate": 0.0, "q_table": table.tolist(), "history": []})
    )
    OmegaConf.save(OmegaConf.create({"seed": 0}), run_dir / "config.yaml")
    path = publish_run(PlannedRun("cliff", "ql_time_gamma1.0", 0, run_dir, "finished"), tmp_path / "runs")
    published = torch.tensor(json.loads(path.read_text())["q_table"], dtype=torch.float64)
    again = tie_robust_success(DEFAULT_LAYOUT, published, p_slip=0.1, max_steps=30)
    assert published.shape == (930, 4) and (again.worst, again.best) == (judged.worst, judged.best)
    assert float(again.worst) == 0.0 < float(again.best) == 1.0

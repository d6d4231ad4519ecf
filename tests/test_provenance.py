"""A run's provenance (torchrl_lp.training.provenance) on real git repositories made here; the runs that write it:
tests/test_recipes.py (a recipe run), tests/test_checkpoint.py (a resumed run), tests/test_published_runs.py (the cliff
study's seed files)."""

import subprocess
import sys
from datetime import datetime, timedelta, timezone
from importlib import metadata

import pytest
from hydra.core.hydra_config import HydraConfig

from torchrl_lp.training.provenance import DISTRIBUTIONS, package_root, run_provenance

GIT_IDENTITY = ["-c", "user.name=test", "-c", "user.email=test@example.com"]


def git(repo, *args):
    return subprocess.run(["git", *GIT_IDENTITY, "-C", str(repo), *args], capture_output=True, text=True, check=True)


@pytest.fixture
def repo(tmp_path):
    """A git repository with one commit of one tracked file."""
    repo = tmp_path / "checkout"
    repo.mkdir()
    git(repo, "init", "-q")
    (repo / "code.py").write_text("x = 1\n")
    git(repo, "add", "code.py")
    git(repo, "commit", "-q", "-m", "first")
    return repo


def test_the_commit_of_a_clean_tree_then_dirty_once_a_tracked_file_changes(repo):
    head = git(repo, "rev-parse", "HEAD").stdout.strip()
    clean = run_provenance(root=repo)
    assert (clean["commit"], clean["dirty"]) == (head, False) and len(head) == 40
    (repo / "notes.txt").write_text("an untracked file: run outputs, notes")
    assert run_provenance(root=repo)["dirty"] is False, "untracked files do not make the tree dirty"
    published = repo / "docs" / "runs" / "cliff" / "row" / "seed0.json"
    published.parent.mkdir(parents=True)
    published.write_text("{}")
    git(repo, "add", "docs")
    git(repo, "commit", "-q", "-m", "a published run")
    head = git(repo, "rev-parse", "HEAD").stdout.strip()
    published.write_text('{"success_rate": 1.0}')  # a sweep republishing a row while it runs the next ones
    assert run_provenance(root=repo)["dirty"] is False, "the published runs are results, not code"
    (repo / "code.py").write_text("x = 2\n")
    assert (run_provenance(root=repo)["commit"], run_provenance(root=repo)["dirty"]) == (head, True)
    git(repo, "commit", "-q", "-am", "second")
    after = run_provenance(root=repo)
    assert after["commit"] == git(repo, "rev-parse", "HEAD").stdout.strip() != head and after["dirty"] is False


def test_no_commit_outside_the_top_of_a_work_tree_nor_without_git(repo, tmp_path, monkeypatch):
    outside = tmp_path / "plain"
    outside.mkdir()
    for root in (outside, tmp_path / "missing"):
        assert (run_provenance(root=root)["commit"], run_provenance(root=root)["dirty"]) == (None, None)
    inside = repo / "site-packages"  # a wheel installed in a repository's .venv is not that repository's code
    inside.mkdir()
    assert run_provenance(root=inside)["commit"] is None
    (repo / "empty").mkdir()
    git(repo / "empty", "init", "-q")
    assert run_provenance(root=repo / "empty")["commit"] is None, "a repository without a commit has no HEAD"
    monkeypatch.setenv("PATH", str(outside))  # no git binary on the PATH
    assert (run_provenance(root=repo)["commit"], run_provenance(root=repo)["dirty"]) == (None, None)


def test_versions_command_overrides_and_start_time():
    before = datetime.now(timezone.utc)
    provenance = run_provenance(command=["train.py", "seed=1"], overrides=["seed=1"])
    assert provenance["versions"]["torch"] == metadata.version("torch") and set(provenance["versions"]) == {
        "python",
        *DISTRIBUTIONS,
    }
    assert provenance["command"] == ["train.py", "seed=1"] and provenance["overrides"] == ["seed=1"]
    assert before <= datetime.fromisoformat(provenance["started_at"]) < before + timedelta(seconds=5)
    assert run_provenance()["commit"] == git(package_root(), "rev-parse", "HEAD").stdout.strip(), "this checkout's"


def test_overrides_come_only_from_the_hydra_job_of_the_run_directory(tmp_path, monkeypatch):
    import hydra

    (tmp_path / "conf").mkdir()
    (tmp_path / "conf" / "app.yaml").write_text("x: 0\n")
    seen = {}

    @hydra.main(version_base="1.3", config_path=str(tmp_path / "conf"), config_name="app")
    def app(cfg):
        seen["job"] = run_provenance(run_dir=HydraConfig.get().runtime.output_dir)
        seen["other"] = run_provenance(run_dir=tmp_path / "other")  # a run in another directory is not this job

    quiet = ["hydra/job_logging=disabled", "hydra/hydra_logging=disabled", "hydra.output_subdir=null"]
    monkeypatch.setattr(sys, "argv", ["app.py", f"hydra.run.dir={tmp_path / 'job'}", *quiet, "x=1"])
    app()
    assert seen["job"]["overrides"] == ["x=1"] and seen["other"]["overrides"] is None

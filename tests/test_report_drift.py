"""The report cannot drift from the runs: rebuilt from ``docs/runs/`` and the claims file alone, the results pages, the
README's status block and the cliff study's pages are exactly what is committed (the figures are drawn, into a
scratch folder, but not compared: their pixels depend on matplotlib's version; their names are in the pages)."""

import shutil
from pathlib import Path

import pytest

from torchrl_lp.mdp.finite_mdp import FiniteMDP
from torchrl_lp.study.report import RECIPE_PATH_PAGE, RESULTS_PAGE, cliff_study_page, write_report
from torchrl_lp.study.rows import ENGINE_ROW_SETS
from torchrl_lp.training.tasks import make_task
from torchrl_lp.transforms import ExactMatch

ROOT = Path(__file__).resolve().parents[1]
REBUILD = "python recipes/reproduce.py --aggregate-only --docs docs --readme README.md"


def test_the_results_pages_and_the_readme_status_are_rebuilt_from_the_runs_alone(tmp_path):
    readme = tmp_path / "README.md"
    shutil.copy(ROOT / "README.md", readme)
    write_report([ROOT / "docs" / "runs"], tmp_path / "docs", readme=readme, figures=False)
    for rebuilt, committed in (
        (tmp_path / "docs" / RESULTS_PAGE, ROOT / "docs" / RESULTS_PAGE),
        (tmp_path / "docs" / RECIPE_PATH_PAGE, ROOT / "docs" / RECIPE_PATH_PAGE),
        (readme, ROOT / "README.md"),
    ):
        assert rebuilt.read_text() == committed.read_text(), f"{committed.name} is stale: run `{REBUILD}`"


@pytest.mark.parametrize(
    "page, row_set, budgets, figures",
    [("README.md", "study", (1000, 10000), True), ("SEARCH.md", "search", (1000, 3000, 10000), False)],
)
def test_the_cliff_study_pages_are_rebuilt_from_its_runs_alone(tmp_path, page, row_set, budgets, figures):
    task = make_task("cliff", metric=ExactMatch("observation"))
    mdp = FiniteMDP.from_cliff(task.layout, p_slip=task.p_slip, max_steps=task.max_steps)
    committed = ROOT / "docs" / "runs" / "cliff" / page
    command = committed.read_text().split("`")[1]  # the page names the command that wrote it
    rebuilt = cliff_study_page(
        ROOT / "docs" / "runs" / "cliff",
        rows=ENGINE_ROW_SETS[row_set](budgets, (0.05, 0.1)),
        command=command,
        figures_dir=tmp_path / "docs" if figures else None,  # drawn where the page's links point from its folder
        links_from=tmp_path / "docs" / "runs" / "cliff",
        mdp=mdp,
        layout=task.layout,
        p_slip=task.p_slip,
    )
    assert rebuilt == committed.read_text(), f"docs/runs/cliff/{page} is stale: run `{command}`"

"""Every docstring example of the installed package runs (imported by package name, as users import it)."""

import doctest
import importlib
import pkgutil

import pytest
import torch

import torchrl_lp
import torchrl_lp.transforms

# torchrl_lp.transforms lives in another folder (a package-dir mapping), so it is walked on its own.
MODULES = sorted(
    {name for _, name, _ in pkgutil.walk_packages(torchrl_lp.__path__, prefix="torchrl_lp.")}
    | {name for _, name, _ in pkgutil.walk_packages(torchrl_lp.transforms.__path__, prefix="torchrl_lp.transforms.")}
    | {"torchrl_lp.transforms"}
)


# Modules with no examples of their own, and why; every other module must have at least one that runs.
WITHOUT_EXAMPLES = {
    "torchrl_lp.analysis": "package index: re-exports, examples live in its modules",
    "torchrl_lp.envs": "package index",
    "torchrl_lp.evaluation": "package index: re-exports, examples live in its modules",
    "torchrl_lp.mdp": "package index: re-exports, examples live in its modules",
    "torchrl_lp.plotting": "package index",
    "torchrl_lp.study": "package index",
    "torchrl_lp.objectives": "package index",
    "torchrl_lp.training": "package index",
    "torchrl_lp.tabular": "package index",
    "torchrl_lp.envs._common": "message templates the envs share, exercised by the envs' tests",
    "torchrl_lp.plotting.doom": "writes figure files (README's)",
    "torchrl_lp.training.algorithms": "learners need a task and an env: tests/test_training.py",
    "torchrl_lp.training.loggers": "loggers write to a run directory",
    "torchrl_lp.training.loop": "a training run: recipes/train.py",
    "torchrl_lp.study.report": "writes plots and tables of finished runs",
    "torchrl_lp.training.tasks": "tasks build engine-backed envs",
}


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    module = importlib.import_module(name)
    torch.manual_seed(0)  # examples that sample (random actions) must not depend on which modules' examples ran before
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"
    assert result.attempted > 0 or name in WITHOUT_EXAMPLES, (
        f"{name} has no docstring example (add one, or list it in WITHOUT_EXAMPLES with why)"
    )


def test_a_module_without_examples_is_caught():
    finder = doctest.DocTestFinder()
    empty = type(importlib)("no_examples")
    empty.__doc__ = "A module whose docstring shows nothing."
    assert sum(len(test.examples) for test in finder.find(empty)) == 0
    assert "no_examples" not in WITHOUT_EXAMPLES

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


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    module = importlib.import_module(name)
    torch.manual_seed(0)  # examples that sample (random actions) must not depend on which modules' examples ran before
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"

"""The supported TorchRL releases (0.14.1 and 0.15.x, torchrl_lp/_torchrl_compat.py), on whichever is installed: the
version check at import, one supported range everywhere it is written, and each difference between the releases
handled as the library relies on. `make test` runs these on the default (0.15), `make test-compat` on 0.14.1."""

import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import tomllib
import torch
from packaging.requirements import Requirement
from packaging.specifiers import SpecifierSet
from packaging.version import Version

from torchrl_lp._torchrl_compat import SUPPORTED_TORCHRL, TORCHRL_VERSION, check_torchrl_version
from torchrl_lp.mdp.cliff_layout import RIGHT, UP
from torchrl_lp.models import make_q_value_actor
from torchrl_lp.training.collectors import make_collector
from torchrl_lp.training.tasks import make_task
from torchrl_lp.transforms import ExactMatch

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("installed", ["0.13.3", "0.14.0", "0.16.0", "0.16.0.dev20270101", "1.0.0", "unknown"])
def test_an_unsupported_torchrl_is_refused_naming_its_version_and_the_supported_range(installed):
    with pytest.raises(ImportError) as raised:
        check_torchrl_version(installed)
    message = str(raised.value)
    assert f"TorchRL {installed} is installed" in message
    assert ">=0.14.1,<0.16 (0.14.1 or 0.15.x)" in message and "pip install 'torchrl>=0.14.1,<0.16'" in message


@pytest.mark.parametrize("installed", ["0.14.1", "0.14.1+cpu", "0.14.2", "0.15.0", "0.15.1rc1", "0.15.9"])
def test_a_supported_torchrl_passes(installed):
    check_torchrl_version(installed)


def test_the_installed_torchrl_is_the_one_checked():
    import torchrl

    assert TORCHRL_VERSION == torchrl.__version__
    check_torchrl_version(TORCHRL_VERSION)


def test_import_fails_at_once_under_an_unsupported_torchrl_before_anything_imports_it(tmp_path):
    # A TorchRL 0.13.3 distribution's metadata ahead of the real one on the path: what importlib.metadata reads first.
    dist_info = tmp_path / "torchrl-0.13.3.dist-info"
    dist_info.mkdir()
    (dist_info / "METADATA").write_text("Metadata-Version: 2.1\nName: torchrl\nVersion: 0.13.3\n")
    code = (
        "import sys\n"
        f"sys.path.insert(0, {str(tmp_path)!r})\n"
        "try:\n"
        "    import torchrl_lp\n"
        "except ImportError as err:\n"
        "    print(err)\n"
        "print(sorted(m for m in ('torch', 'torchrl', 'tensordict') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.splitlines() == [
        "torchrl-lp needs TorchRL >=0.14.1,<0.16 (0.14.1 or 0.15.x), but TorchRL 0.13.3 is installed: "
        "pip install 'torchrl>=0.14.1,<0.16' (pip picks the tensordict that goes with it).",
        "[]",
    ]


def pins(path: Path) -> dict[str, Version]:
    """The ``name==version`` lines of a constraints file."""
    found = {}
    for line in path.read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, _, version = line.partition("==")
            found[name.strip()] = Version(version.strip())
    return found


def test_one_supported_range_required_checked_and_pinned_at_both_ends():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    required = {r.name: r.specifier for r in map(Requirement, project["dependencies"])}
    assert required["torchrl"] == SpecifierSet(SUPPORTED_TORCHRL)
    stacks = {path.name: pins(path) for path in sorted((ROOT / "constraints").glob("torchrl-*.txt"))}
    assert {str(stack["torchrl"]) for stack in stacks.values()} == {"0.14.1", "0.15.0"}
    for name, stack in stacks.items():
        torchrl, tensordict = stack["torchrl"], stack["tensordict"]
        assert name == f"torchrl-{torchrl.major}.{torchrl.minor}.txt"
        assert torchrl in required["torchrl"] and tensordict in required["tensordict"]
        assert (tensordict.major, tensordict.minor) == (torchrl.major, torchrl.minor), f"{name}: tensordict to match"


# TorchRL 0.15's shared-memory weight sync warns (FutureWarning) unless told how workers read the weights; 0.14 has no
# such choice. Either way the loop relies on one thing: a worker acts with the weights sent by update_policy_weights_.
def test_worker_collectors_act_with_the_weights_sent_and_warn_of_nothing():
    task = make_task("cliff", metric=ExactMatch("observation"))
    q_table, in_key = task.q_network(task.make_env(1, 0))
    policy = make_q_value_actor(q_table, num_actions=4, in_key=in_key)
    with torch.no_grad():
        q_table.table[:, UP] = 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("error", FutureWarning)
        collector = make_collector(
            "multisync",
            task.make_env,
            policy,
            num_envs=2,
            num_workers=1,
            max_steps=task.max_steps,
            seed=0,
            total_frames=2 * 2 * task.max_steps,
        )
        try:
            batches = iter(collector)
            assert set(next(batches)["action"].tolist()) == {UP}
            with torch.no_grad():
                q_table.table.zero_()
                q_table.table[:, RIGHT] = 1.0
            collector.update_policy_weights_()
            assert set(next(batches)["action"].tolist()) == {RIGHT}
        finally:
            collector.shutdown()

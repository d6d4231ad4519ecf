"""The wheel installs `transforms/` as `torchrl_lp.transforms` and no top-level `transforms` module."""

import os
import pathlib
import shutil
import subprocess
import sys
import zipfile

import pytest
import tomllib

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    # Build from a copy of the sources: an in-tree build/ folder could carry stale modules into the wheel.
    source = tmp_path_factory.mktemp("source")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, source / name)
    for folder in ("torchrl_lp", "transforms"):
        shutil.copytree(ROOT / folder, source / folder, ignore=shutil.ignore_patterns("__pycache__"))
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "--no-build-isolation", "-q", "-w", str(out)],
        check=True,
        cwd=out,
    )
    (path,) = out.glob("torchrl_lp-*.whl")
    return path


def test_wheel_maps_transforms_folder_into_the_package(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    assert "torchrl_lp/transforms/__init__.py" in names
    assert "torchrl_lp/transforms/functional.py" in names
    top_level = {name.split("/")[0] for name in names}
    assert "transforms" not in top_level
    assert {t for t in top_level if not t.endswith(".dist-info")} == {"torchrl_lp"}


def test_every_package_folder_is_listed_and_shipped(wheel):
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    on_disk = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "torchrl_lp").rglob("__init__.py")}
    on_disk |= {
        "torchrl_lp.transforms" + "".join("." + part for part in p.parent.relative_to(ROOT / "transforms").parts)
        for p in (ROOT / "transforms").rglob("__init__.py")
    }
    assert on_disk == listed, "pyproject.toml's package list and the package folders differ"
    names = set(zipfile.ZipFile(wheel).namelist())
    for package in listed:
        assert package.replace(".", "/") + "/__init__.py" in names


def test_installed_wheel_imports_from_a_clean_directory(wheel, tmp_path):
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)], check=True
    )
    code = (
        "import importlib.util, sys; sys.path.insert(0, sys.argv[1]);"
        "import torchrl_lp.transforms as t; assert t.__file__.startswith(sys.argv[1]), t.__file__;"
        "from torchrl_lp.transforms import LoopMaskTransform, GridCell;"
        "assert importlib.util.find_spec('transforms') is None; print('ok')"
    )
    clean = {key: value for key, value in os.environ.items() if key != "PYTHONPATH"}  # a PYTHONPATH=. run, too
    result = subprocess.run(
        [sys.executable, "-c", code, str(target)], cwd=tmp_path, capture_output=True, text=True, env=clean
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"

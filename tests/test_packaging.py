"""The wheel installs `transforms/` as `torchrl_lp.transforms` and no top-level `transforms` module; it ships the
recipes with their configs and console scripts, which train and record a video from a clean venv outside the
repository."""

import json
import os
import pathlib
import shutil
import subprocess
import sys
import sysconfig
import zipfile

import imageio.v3 as iio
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


def test_the_wheel_ships_the_recipes_configs_and_console_scripts(wheel):
    archive = zipfile.ZipFile(wheel)
    names = set(archive.namelist())
    configs = {p.relative_to(ROOT).as_posix() for p in (ROOT / "torchrl_lp" / "recipes" / "conf").rglob("*.yaml")}
    assert configs and configs <= names, sorted(configs - names)
    (entry_points,) = [name for name in names if name.endswith(".dist-info/entry_points.txt")]
    scripts = archive.read(entry_points).decode()
    for recipe in ("train", "evaluate", "reproduce", "compare"):
        assert f"torchrl-lp-{recipe} = torchrl_lp.recipes.{recipe}:main" in scripts


@pytest.mark.slow
def test_the_installed_wheel_trains_and_records_a_video_outside_the_repository(wheel, tmp_path):
    venv, work = tmp_path / "venv", tmp_path / "work"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    # The dependencies (torch, TorchRL, hydra, imageio, ...) come from this interpreter's site-packages, added as a
    # plain path: Python reads no .pth file there, so the checkout's editable install stays out of the new venv.
    (pathlib.Path(site) / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", str(wheel)], check=True
    )
    work.mkdir()
    clean = {key: value for key, value in os.environ.items() if key != "PYTHONPATH"}

    def run(script, *args):
        result = subprocess.run([venv / "bin" / script, *args], cwd=work, capture_output=True, text=True, env=clean)
        assert result.returncode == 0, result.stderr[-3000:]
        return result.stdout

    where = run("python", "-c", "import torchrl_lp.recipes as r; print(r.__file__)")
    assert where.startswith(site), where
    run("torchrl-lp-train", "env=cliff", "algo=ql_lp", "train.episodes=20", "progress=false")
    (results,) = work.glob("outputs/cliff/ql_lp_gamma1.0/*/seed0/results.json")
    saved = json.loads(results.read_text())
    assert saved["train_episodes"] >= 20 and saved["eval_episodes"] == 1000
    assert saved["provenance"]["commit"] is None, "the wheel's package, not the checkout's"
    printed = run("torchrl-lp-evaluate", f"run_dir={results.parent}", "episodes=20", "video=true")
    evaluation = json.loads((results.parent / "evaluate.json").read_text())
    assert evaluation["video"] == str(results.parent / "evaluate.mp4") and f"video: {evaluation['video']}" in printed
    frames = iio.imread(evaluation["video"], plugin="FFMPEG", index=None)
    assert frames.shape == (evaluation["video_frames"], 80, 96, 3)
    assert "QL-LP gamma=1.0 seed=0" in run("torchrl-lp-compare", "outputs", "--out", "cmp.png")

"""The documentation site builds with warnings as errors, and every code block of it (``docs/**/*.md``) runs as
written, the output it shows being the output it prints (see ``code_blocks.py``)."""

import pathlib
import subprocess
import sys

import pytest
from code_blocks import ROOT, Block, blocks, run_block
from hydra.errors import HydraException

PAGES = sorted((ROOT / "docs").rglob("*.md"))
BLOCKS = [block for page in PAGES for block in blocks(page)]


def test_the_site_builds_with_warnings_as_errors(tmp_path):
    """``make docs``: a broken link, a page outside the nav or a docstring mkdocstrings cannot render fails it."""
    build = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0, build.stderr[-3000:]
    assert (tmp_path / "site" / "results" / "index.html").is_file()


def test_the_pages_show_code_and_its_output():
    assert {"docs/loop_mask.md", "docs/recipes.md", "docs/envs/cliff.md"} <= {b.page for b in BLOCKS}
    assert sum(b.expected_output is not None for b in BLOCKS) >= 5


@pytest.mark.parametrize("block", BLOCKS, ids=lambda b: b.name)
def test_docs_block_runs(block, tmp_path: pathlib.Path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run_block(block)


@pytest.mark.parametrize(
    "block",
    [
        Block("page.md", 0, "python", "print(1 + 1)\n", "3\n"),
        Block("page.md", 1, "bash", "python recipes/train.py algo=nope\n", None),
        Block("page.md", 2, "bash", "python recipes/train.py train.epsiodes=3\n", None),
        Block("page.md", 3, "bash", "python recipes/compare.py runs --no-such-option\n", None),
        Block("page.md", 4, "bash", "make no-such-target\n", None),
    ],
    ids=["wrong output", "unknown choice", "unknown key", "unknown option", "unknown target"],
)
def test_a_wrong_block_fails(block):
    with pytest.raises((AssertionError, HydraException)):  # a mismatch, or hydra naming the key / choice
        run_block(block)


def test_output_is_matched_with_ellipsis():
    run_block(Block("page.md", 0, "python", "print('loop rate', 0.123456)\n", "loop rate ...\n"))

"""Every code block of the documentation site (``docs/**/*.md``) runs as written, and the output it shows is the
output it prints (see ``code_blocks.py``)."""

import pathlib

import pytest

from code_blocks import ROOT, blocks, run_block

PAGES = sorted((ROOT / "docs").rglob("*.md"))
BLOCKS = [block for page in PAGES for block in blocks(page)]


def test_the_pages_show_code_and_its_output():
    assert {"docs/loop_mask.md", "docs/recipes.md", "docs/envs/cliff.md"} <= {b.page for b in BLOCKS}
    assert sum(b.expected_output is not None for b in BLOCKS) >= 5


@pytest.mark.parametrize("block", BLOCKS, ids=lambda b: b.name)
def test_docs_block_runs(block, tmp_path: pathlib.Path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run_block(block)

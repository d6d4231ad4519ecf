"""Every code block of the README runs as written, and the output it shows is the output it prints (see
``code_blocks.py``). The README stays a landing page: under 12,000 characters, with the status-table markers."""

import pathlib

import pytest
from code_blocks import ROOT, blocks, run_block

README = ROOT / "README.md"
BLOCKS = blocks(README)


def test_readme_is_a_landing_page():
    text = README.read_text()
    assert len(text) <= 12_000, f"README.md has {len(text)} characters; move detail to docs/"
    assert text.count("<!-- status:start -->") == 1 and text.index("<!-- status:start -->") < text.index(
        "<!-- status:end -->"
    )
    assert sum(b.kind == "python" for b in BLOCKS) >= 1 and any(b.expected_output for b in BLOCKS)


@pytest.mark.parametrize("block", BLOCKS, ids=lambda b: b.name)
def test_readme_block_runs(block, tmp_path: pathlib.Path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run_block(block)

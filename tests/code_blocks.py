"""The code blocks of a Markdown page, and how each kind is run by ``test_readme.py`` / ``test_docs.py``.

- ```python: executed as written (in a scratch directory). When ``<!-- output -->`` and a ```text block follow it,
  its printed output must match that text (doctest's checker: ``...`` matches anything, whitespace normalised).
- ```bash: every ``python recipes/train.py`` / ``recipes/evaluate.py`` command is composed with its overrides (every
  key and group choice must exist, and the config must validate); a console script ``torchrl-lp-<recipe>`` is checked
  as ``python recipes/<recipe>.py``, which calls the same main; other ``recipes/`` and ``benchmarks/`` scripts must
  exist and accept the ``--options`` shown (their ``--help``); ``python -m module`` must be importable;
  ``python -c`` code must compile; ``make TARGET`` must be a Makefile target; ``pip install`` is not run.
- ```text, ```yaml, ```bibtex: not code (maps, trees, outputs, configs shown as text).
"""

from __future__ import annotations

import doctest
import importlib.util
import io
import re
import shlex
from contextlib import redirect_stdout
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from conftest import run_script_in_process
from hydra import compose, initialize_config_dir

import torchrl_lp.training  # noqa: F401  (registers hydra's algo=<family>_lp aliases, as recipes/train.py's import does)
from torchrl_lp.recipes import CONFIG_DIR

ROOT = Path(__file__).resolve().parents[1]
CONF = CONFIG_DIR
FENCE = re.compile(r"^```(\w*)\n(.*?)^```\n(?:<!-- output -->\n```text\n(.*?)^```\n)?", re.S | re.M)
RUN_KINDS = ("python", "bash")
NOT_CODE = ("text", "yaml", "bibtex")
CONSOLE_SCRIPTS = {f"torchrl-lp-{name}": f"recipes/{name}.py" for name in ("train", "evaluate", "reproduce", "compare")}
UNKNOWN_KIND_ERR = (
    "{page} block {index}: a code block needs a language: python or bash (run), or text / yaml / bibtex (shown only); "
    "got {kind!r}."
)


@dataclass(frozen=True)
class Block:
    page: str
    index: int
    kind: str
    code: str
    expected_output: str | None

    @property
    def name(self) -> str:
        return f"{self.page}#{self.index}"


def blocks(path: Path) -> list[Block]:
    text = path.read_text()
    found = [
        Block(path.relative_to(ROOT).as_posix(), i, m.group(1), m.group(2), m.group(3))
        for i, m in enumerate(FENCE.finditer(text))
    ]
    for block in found:
        if block.kind not in RUN_KINDS + NOT_CODE:
            raise ValueError(UNKNOWN_KIND_ERR.format(page=block.page, index=block.index, kind=block.kind))
    return found


def run_block(block: Block) -> None:
    if block.kind == "python":
        run_python(block)
    elif block.kind == "bash":
        for line in block.code.splitlines():
            check_command(line, block)


def run_python(block: Block) -> None:
    printed = io.StringIO()
    with redirect_stdout(printed):
        exec(compile(block.code, block.name, "exec"), {"__name__": "__docs__"})
    if block.expected_output is not None:
        checker = doctest.OutputChecker()
        flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
        assert checker.check_output(block.expected_output, printed.getvalue(), flags), (
            f"{block.name}: printed\n{printed.getvalue()}\ninstead of\n{block.expected_output}"
        )


@cache
def script_help(script: str) -> str:
    result = run_script_in_process(ROOT / script, "--help", cwd=ROOT)
    assert result.returncode == 0, result.stderr[-2000:]
    return result.stdout


def compose_recipe(config_name: str, overrides: list[str]):
    # A sweep (a,b) is checked on its first value; hydra's own settings are not part of the job's config.
    job = [o.split("=", 1)[0] + "=" + o.split("=", 1)[1].split(",")[0] for o in overrides if not o.startswith("hydra.")]
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name=config_name, overrides=job)


def check_command(line: str, block: Block) -> None:
    words = shlex.split(line, comments=True)
    if not words:
        return
    if words[0] in CONSOLE_SCRIPTS:
        words = ["python", CONSOLE_SCRIPTS[words[0]], *words[1:]]
    where = f"{block.name}: {line!r}"
    if words[0] == "make":
        targets = set(re.findall(r"^([\w-]+):", (ROOT / "Makefile").read_text(), flags=re.M))
        assert set(words[1:]) <= targets, f"{where}: not a Makefile target"
    elif words[0] == "pip" or words[:3] == ["python", "-m", "pip"]:
        return
    elif words[0].endswith("python") and words[1] == "-c":
        compile(words[2], where, "exec")
    elif words[0].endswith("python") and words[1] == "-m":
        if words[2] != "pytest":
            assert importlib.util.find_spec(words[2]) is not None, f"{where}: no module {words[2]}"
    elif words[0].endswith("python") and words[1] in ("recipes/train.py", "recipes/evaluate.py"):
        overrides = [w for w in words[2:] if w not in ("-m", "--multirun")]
        cfg = compose_recipe("config" if words[1].endswith("train.py") else "evaluate", overrides)
        if words[1].endswith("train.py"):
            from torchrl_lp.training import validate_config

            validate_config(cfg)
    elif words[0].endswith("python") and words[1].startswith(("recipes/", "benchmarks/")):
        assert (ROOT / words[1]).is_file(), f"{where}: no such script"
        options = [w.split("=")[0] for w in words[2:] if w.startswith("--")]
        missing = [o for o in options if o not in script_help(words[1])]
        assert not missing, f"{where}: {words[1]} --help knows no {missing}"
    else:
        raise AssertionError(
            f"{where}: a bash block may hold make, pip, python -m/-c, recipes/ or benchmarks/ and torchrl-lp-* "
            "commands only"
        )

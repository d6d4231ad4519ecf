"""The layer contract (docs/contributing.md): a package of the library imports only packages below it (so only the
recipes import the study); every import counts, at module level or inside a function, so a lazy import cannot hide an
arrow that runs back up. The package-level import graph has no cycle."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Top to bottom; a package may import only packages of the layers below its own.
LAYERS = (
    ("recipes",),
    ("study",),
    ("training",),
    ("plotting",),
    ("tabular", "envs"),
    ("objectives", "analysis", "models"),
    ("evaluation", "mdp", "transforms", "_torchrl_compat"),
)
RANK = {package: len(LAYERS) - depth for depth, packages in enumerate(LAYERS) for package in packages}
#: Applications of the library: only a package above them imports them, never the top-level ``torchrl_lp``.
APPLICATIONS = ("recipes", "study")
PACKAGE = "torchrl_lp"
#: Where each installed package's sources are, under the repository root: ``transforms/`` is ``torchrl_lp.transforms``.
SOURCES = {PACKAGE: "torchrl_lp", f"{PACKAGE}.transforms": "transforms"}


def library_modules(root: Path):
    """``(module name, path, is a package)`` of every ``.py`` file of the library under ``root``."""
    for prefix, folder in ((prefix, root / folder) for prefix, folder in SOURCES.items()):
        for path in sorted(folder.rglob("*.py")):
            parts = [*path.relative_to(folder).with_suffix("").parts]
            is_package = parts[-1] == "__init__"
            if is_package:
                parts.pop()
            yield ".".join([prefix, *parts]), path, is_package


def imported_modules(module: str, path: Path, is_package: bool):
    """``(line, imported module)`` of every import in ``path``, relative imports resolved; ``from P import name``
    yields ``P.name`` too when ``P`` is the top package (its names are its subpackages)."""
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            yield from ((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package.rsplit(".", node.level - 1)[0] if node.level else ""
            base = ".".join(part for part in (base, node.module) if part)
            if base == PACKAGE:
                yield from ((node.lineno, f"{base}.{alias.name}") for alias in node.names)
            else:
                yield node.lineno, base


def package_of(module: str) -> str | None:
    """The library package (``torchrl_lp.<package>``) a module belongs to: None outside the library, "" for the top."""
    parts = module.split(".")
    if parts[0] != PACKAGE:
        return None
    return parts[1] if len(parts) > 1 else ""


def layer_violations(root: Path) -> tuple[list[str], dict[str, set[str]]]:
    """Every import that crosses the layers the wrong way, as ``"<file>:<line>: <module> imports <module> (...)"``,
    and the package-level import graph."""
    violations, graph = [], {}
    for module, path, is_package in library_modules(root):
        importer = package_of(module)
        for line, imported in imported_modules(module, path, is_package):
            target = package_of(imported)
            if target is None or target == importer or target == "":
                continue
            graph.setdefault(importer, set()).add(target)
            if importer not in RANK and importer != "":
                why = f"{importer!r} is in no layer of LAYERS"
            elif target not in RANK:
                why = f"{target!r} is in no layer of LAYERS"
            elif (importer == "" and target in APPLICATIONS) or (importer != "" and RANK[target] >= RANK[importer]):
                allowed = sorted(p for p in RANK if importer == "" or RANK[p] < RANK[importer])
                why = f"{importer or PACKAGE!r} may import only {[p for p in allowed if p not in APPLICATIONS]}"
            else:
                continue
            violations.append(f"{path.relative_to(root).as_posix()}:{line}: {module} imports {imported} ({why})")
    return violations, graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every cycle found by a depth-first walk of ``graph`` (each as the path that closes it)."""
    found, done = [], set()

    def walk(node, path):
        if node in path:
            found.append([*path[path.index(node) :], node])
            return
        if node in done:
            return
        for following in sorted(graph.get(node, ())):
            walk(following, [*path, node])
        done.add(node)

    for node in sorted(graph):
        walk(node, [])
    return found


def test_no_import_crosses_the_layers_the_wrong_way():
    violations, _ = layer_violations(ROOT)
    assert not violations, "imports against the layers:\n" + "\n".join(violations)


def test_the_package_import_graph_has_no_cycle():
    _, graph = layer_violations(ROOT)
    assert {"study", "training", "tabular", "mdp"} <= set(graph) | {p for targets in graph.values() for p in targets}
    assert not cycles(graph), cycles(graph)


def write(root: Path, relative: str, text: str = "") -> None:
    path = root / relative
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def test_the_checker_finds_an_import_up_the_layers_even_inside_a_function(tmp_path):
    write(tmp_path, "torchrl_lp/__init__.py")
    write(tmp_path, "torchrl_lp/mdp/__init__.py")
    write(
        tmp_path,
        "torchrl_lp/analysis/__init__.py",
        "from torchrl_lp.mdp import grid\nfrom torchrl_lp.transforms import x\n",
    )
    write(
        tmp_path,
        "torchrl_lp/mdp/grid.py",
        "import math\n\n\ndef late():\n    from ..training import loop\n    return loop\n",
    )
    write(
        tmp_path, "torchrl_lp/training/__init__.py", "from torchrl_lp.mdp import grid\nimport torchrl_lp.study.rows\n"
    )
    write(tmp_path, "torchrl_lp/study/__init__.py", "from torchrl_lp import training\n")
    write(tmp_path, "torchrl_lp/extra.py", "from torchrl_lp import mdp\n")
    write(tmp_path, "transforms/__init__.py", "from .functional import loop_mask\n")
    write(tmp_path, "transforms/functional.py", "from torchrl_lp.mdp import grid\n")
    violations, graph = layer_violations(tmp_path)
    assert violations == [
        "torchrl_lp/extra.py:1: torchrl_lp.extra imports torchrl_lp.mdp ('extra' is in no layer of LAYERS)",
        "torchrl_lp/mdp/grid.py:5: torchrl_lp.mdp.grid imports torchrl_lp.training ('mdp' may import only [])",
        "torchrl_lp/training/__init__.py:2: torchrl_lp.training imports torchrl_lp.study.rows ('training' may import "
        "only ['_torchrl_compat', 'analysis', 'envs', 'evaluation', 'mdp', 'models', 'objectives', 'plotting', "
        "'tabular', 'transforms'])",
        "transforms/functional.py:1: torchrl_lp.transforms.functional imports torchrl_lp.mdp ('transforms' may import "
        "only [])",
    ]
    assert cycles(graph) == [["mdp", "training", "mdp"], ["training", "study", "training"]]


def test_the_contributing_page_shows_these_layers():
    page = (ROOT / "docs" / "contributing.md").read_text()
    block = page.split("<!-- layers:start -->")[1].split("<!-- layers:end -->")[0]
    rows = [line.split("  ")[0].strip() for line in block.splitlines() if line.strip() and not line.startswith("```")]
    assert tuple(tuple(row.split(", ")) for row in rows) == LAYERS


def test_no_module_shadows_the_stdlib_or_a_builtin():
    import builtins
    import sys

    taken = set(sys.stdlib_module_names) | set(dir(builtins))
    shadows = [
        str(path.relative_to(ROOT))
        for _, path, is_package in library_modules(ROOT)
        if (path.parent.name if is_package else path.stem) in taken
    ]
    assert shadows == []

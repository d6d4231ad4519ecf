"""The study's published runs, ``docs/runs/<env>/<row>/seed<k>.json``: the record every report is built from.

:func:`write_published` writes every producer's published runs (atomically, never without the run's ``config``);
:func:`publish_run` copies a finished recipe run's ``results.json`` (history thinned) there, the seed-batched cliff
engine (:mod:`torchrl_lp.study.cliff`) writes its own; :func:`load_runs` reads such trees back, one run per
(env, row, seed), and :func:`load_row` one row's directory.

A published run is a JSON object with at least ``seed``, ``success_rate`` (the final greedy evaluation) and ``config``
(what identifies the run: :func:`~torchrl_lp.study.sweep.plan_runs` compares it with the row's); the report
also reads, where present, ``exact_greedy_success_worst`` (the cliff's exact success of the greedy policy under the
worst-case tie-break, used instead of ``success_rate`` where present, :func:`run_success`; ``_best`` tells a fragile
seed), ``optimal_success_rate``, ``train_frames``, ``train_episodes``,
``wall_time_s`` and ``history`` (rows with ``episodes`` and ``exact_success`` or ``eval_success``).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from torchrl_lp.training.run_dir import CONFIG_FILE, RESULTS_FILE

__all__ = [
    "PlannedRun",
    "dense_json",
    "load_row",
    "load_runs",
    "publish_run",
    "published_path",
    "run_success",
    "thin_history",
    "write_published",
]

HISTORY_POINTS = 100  # a published run keeps at most this many history rows (evenly spaced, the last included)
SEED_FILE = "seed{seed}.json"

NO_CONFIG_ERR = (
    "{path} was not written: a published run needs its 'config', or a later sweep cannot tell it from a run "
    "of another config."
)
NO_TIE_ROBUST_ERR = (
    "{where} has an exact greedy success but no exact_greedy_success_worst: it was made before the tie-robust "
    "evaluation; rerun it (recipes/study_cliff.py, recipes/reproduce.py) so that ties are judged."
)
NO_RUNS_ERR = "No published runs under {root}: run the sweeps first (recipes/reproduce.py without --aggregate-only)."


@dataclass(frozen=True)
class PlannedRun:
    """One (row, seed) run of a sweep: its run directory and its state (:func:`~torchrl_lp.study.sweep.plan_runs`)."""

    env: str
    row: str
    seed: int
    run_dir: Path
    state: str  # "finished" | "published" | "resume" | "new"


def published_path(runs_root: str | Path, env: str, row: str, seed: int) -> Path:
    return Path(runs_root) / env / row / SEED_FILE.format(seed=seed)


def thin_history(history: list[dict[str, Any]], points: int = HISTORY_POINTS) -> list[dict[str, Any]]:
    """At most ``points`` rows of ``history``, evenly spaced, the last one kept; rows with an evaluation are preferred
    only through the spacing (every row keeps all its keys).

    Examples:
        >>> [row["episodes"] for row in thin_history([{"episodes": e} for e in range(1, 11)], points=4)]
        [1, 4, 7, 10]
    """
    if len(history) <= points:
        return list(history)
    step = (len(history) - 1) / (points - 1)
    return [history[round(i * step)] for i in range(points)]


def publish_run(run: PlannedRun, runs_root: str | Path) -> Path:
    """Copies the finished run's results.json, its history thinned, with its resolved config to
    ``<runs_root>/<env>/<row>/seed<k>.json``: the config lets a later sweep skip it without the run directory. A
    tabular run keeps its whole Q-table (a time-indexed one too), so that its exact figures can be judged again."""
    results = json.loads((run.run_dir / RESULTS_FILE).read_text())
    results["history"] = thin_history(results.get("history", []))
    results["row"] = run.row
    results["config"] = OmegaConf.to_container(OmegaConf.load(run.run_dir / CONFIG_FILE), resolve=True)
    return write_published(published_path(runs_root, run.env, run.row, run.seed), results)


def dense_json(results: dict[str, Any]) -> str:
    """A published run as one line of JSON without spaces (what :func:`publish_run` writes)."""
    return json.dumps(results, separators=(",", ":"))


def write_published(
    path: str | Path, results: dict[str, Any], *, dumps: Callable[[dict[str, Any]], str] = dense_json
) -> Path:
    """Writes one published run, ``dumps(results)``, to ``path`` atomically: a writer killed midway leaves the previous
    file (or none), never half of one. A run without its ``config`` is refused (:data:`NO_CONFIG_ERR`).

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as root:
        ...     write_published(
        ...         Path(root, "cliff", "row", "seed0.json"), {"seed": 0, "success_rate": 1.0, "config": {}}
        ...     ).name
        'seed0.json'
    """
    path = Path(path)
    if results.get("config") is None:
        raise ValueError(NO_CONFIG_ERR.format(path=path))
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(".json.tmp")
    temporary.write_text(dumps(results))
    temporary.replace(path)
    return path


def run_success(run: dict[str, Any]) -> float:
    """A run's success: where the env has an exact model, the exact success of its greedy policy under the
    worst-case tie-break (``exact_greedy_success_worst``); else its final greedy evaluation (``success_rate``).

    Raises:
        ValueError: a run with an exact figure but no tie-robust one (:data:`NO_TIE_ROBUST_ERR`).
    """
    if run.get("exact_greedy_success_worst") is not None:
        return float(run["exact_greedy_success_worst"])
    if run.get("exact_greedy_success") is not None:
        raise ValueError(NO_TIE_ROBUST_ERR.format(where=_where(run)))
    return float(run["success_rate"])


def _where(run: dict[str, Any]) -> str:
    return f"runs/{run.get('env', '?')}/{run.get('row', '?')}/seed{run.get('seed', '?')}.json"


def _seed_files(row_dir: Path) -> list[tuple[int, Path]]:
    return sorted((int(path.stem.removeprefix("seed")), path) for path in row_dir.glob(SEED_FILE.format(seed="*")))


def load_row(row_dir: str | Path) -> list[dict[str, Any]]:
    """Every seed's published run of one row directory (``<root>/<env>/<row>``), by seed."""
    return [json.loads(path.read_text()) for _, path in _seed_files(Path(row_dir))]


def load_runs(*roots: str | Path) -> list[dict[str, Any]]:
    """Every published run ``<root>/<env>/<row>/seed<k>.json`` of ``roots``, one per (env, row, seed): a seed found
    under several roots counts once (the first root wins). Each run gets ``env``, ``row`` and ``seed`` from its path."""
    seen: dict[tuple[str, str, int], dict[str, Any]] = {}
    for root in roots:
        for row_dir in sorted(p for p in Path(root).glob("*/*") if p.is_dir()):
            env, row = row_dir.parent.name, row_dir.name
            for seed, path in _seed_files(row_dir):
                if (env, row, seed) not in seen:
                    seen[env, row, seed] = {**json.loads(path.read_text()), "env": env, "row": row, "seed": seed}
    if not seen:
        raise FileNotFoundError(NO_RUNS_ERR.format(root=", ".join(map(str, roots))))
    return [seen[key] for key in sorted(seen)]

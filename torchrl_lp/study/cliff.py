"""The cliff study on the seed-batched tabular engine: its rows (:mod:`torchrl_lp.study.rows`, the engine's row sets)
run over seeds, one ``results.json``-like file per (row, seed), and a summary table.

Each seed's file holds the keys of the recipe path's ``results.json`` (``training/loop.py: finish``) plus ``"row"``
(:func:`~torchrl_lp.study.rows.row_name`), ``provenance`` (:func:`~torchrl_lp.training.provenance.run_provenance`, one
per batch) and the engine's ``config`` (a :class:`~torchrl_lp.tabular.engine.TabularConfig` as a dict; with the task's
keys of :func:`cliff_references`, it identifies the run), so one report reads both; files are written by the
published-run writer (:func:`~torchrl_lp.study.published.write_published`) in this module's :func:`compact_json`.

``exact_greedy_success`` is the exact success of the table's lowest-index greedy policy, the one the sampled
evaluation (``success_rate``) acted by; ``exact_greedy_success_worst``, ``_best`` and ``_uniform`` are the same under
every way of breaking the ties within ``tie_tolerance`` (:func:`~torchrl_lp.analysis.oracle.tie_robust_success`):
the summary judges a row by the worst and counts the seeds whose worst and best differ as fragile. Each file keeps its
Q-table at full float64 precision (JSON's float repr round-trips it), a time-aware one in the recipe path's
time-indexed layout (:func:`~torchrl_lp.tabular.engine.time_indexed_tables`), so that any seed can be re-judged.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from torchrl_lp.analysis import exact_references, tie_robust_figures
from torchrl_lp.evaluation import bootstrap_interval, wilson_interval
from torchrl_lp.study.published import SEED_FILE, load_row, write_published
from torchrl_lp.study.rows import Row, row_name, tabular_config
from torchrl_lp.tabular.engine import (
    STRUCTURAL_FIELDS,
    TabularConfig,
    evaluate_sampled,
    exact_greedy_success,
    tie_robust_greedy_success,
    time_indexed_tables,
    train_slots,
)
from torchrl_lp.training.configs import algo_name
from torchrl_lp.training.provenance import run_provenance

__all__ = ["cliff_references", "compact_json", "format_summary", "run_rows", "summarise"]

HISTORY_POINTS = (
    50  # the learning curve (exact greedy success) is logged at most this many times, at least every 50 episodes
)
WORST, BEST = "exact_greedy_success_worst", "exact_greedy_success_best"
NO_TIE_ROBUST_ERR = (
    "row {row!r} seed {seed}: the seed file has no {keys} (written before the tie-robust evaluation); rerun the row "
    "(recipes/study_cliff.py) to summarise it."
)


def cliff_references(layout, *, p_slip: float, max_steps: int, gamma: float) -> dict[str, Any]:
    """The fixed keys of a cliff run's file: the task (layout, ``p_slip``, ``max_steps``: with the file's ``config``,
    ``seed`` and ``eval_episodes``, what identifies the run) and the oracle's yardsticks
    (:func:`torchrl_lp.analysis.exact_references`, the keys the recipe path writes).

    Examples:
        >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT
        >>> refs = cliff_references(DEFAULT_LAYOUT, p_slip=0.1, max_steps=30, gamma=0.9)
        >>> refs["p_slip"], refs["max_steps"], refs["optimal_success_rate"], round(
        ...     refs["discounted_optimal_success"], 4
        ... )
        (0.1, 30, 1.0, 0.9373)
    """
    return {
        "layout": layout,
        "p_slip": float(p_slip),
        "max_steps": int(max_steps),
        **exact_references(layout, gamma=gamma, p_slip=p_slip, max_steps=max_steps),
    }


def _batch_key(config: TabularConfig) -> tuple:
    return tuple(getattr(config, name) for name in STRUCTURAL_FIELDS) + (
        (config.gamma,) if config.family == "mc" else ()
    )


def run_rows(
    mdp,
    rows: Iterable[Row],
    seeds: Sequence[int],
    out_dir: str | Path,
    *,
    references: dict[float, dict[str, Any]] | None = None,
    eval_episodes: int = 1000,
    progress=None,
) -> list[Path]:
    """Trains and evaluates every (row, seed) whose file is missing and writes ``<out_dir>/<row>/seed<k>.json``; rows
    that share the program's shape (:data:`~torchrl_lp.tabular.engine.STRUCTURAL_FIELDS`) run in one batch. Returns
    the files written.

    Args:
        mdp: the :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`.
        rows: the engine's rows (:mod:`torchrl_lp.study.rows`: each pins its epsilon and episodes).
        seeds: the seeds of every row.
        out_dir: e.g. ``docs/runs/cliff``.

    Keyword Args:
        references: ``gamma -> dict`` of fixed keys added to every file of that gamma (the cliff's ``layout``,
            ``optimal_success_rate``, ``discounted_optimal_success``), or None.
        eval_episodes: sampled greedy episodes per seed (the recipe path's ``eval.final_episodes``).
        progress: a tqdm factory ``(total, desc) -> bar``, or None.
    """
    pending: dict[tuple, list[tuple[str, TabularConfig, int]]] = {}
    for row in rows:
        name, config = row_name(row), tabular_config(row)
        for seed in seeds:
            if not (Path(out_dir) / name / SEED_FILE.format(seed=seed)).is_file():
                pending.setdefault(_batch_key(config), []).append((name, config, seed))
    written = []
    for slots in pending.values():
        slot_configs, slot_seeds = [c for _, c, _ in slots], [s for _, _, s in slots]
        names = {name for name, _, _ in slots}
        bar = (
            progress(slot_configs[0].episodes, f"{len(names)} rows x {len(slot_seeds) // len(names)} seeds")
            if progress is not None
            else None
        )
        provenance = run_provenance()  # the batch's start, shared by its seed files
        started = time.perf_counter()
        exact = lambda policy: exact_greedy_success(mdp, policy)  # noqa: E731
        curve_every = max(50, slot_configs[0].episodes // HISTORY_POINTS)
        result = train_slots(mdp, slot_configs, slot_seeds, exact_success=exact, curve_every=curve_every, progress=bar)
        sampled = evaluate_sampled(mdp, result.policy, result.seeds, episodes=eval_episodes)
        final = exact(result.policy)
        tie_robust = tie_robust_greedy_success(mdp, result.q)
        tables = time_indexed_tables(mdp, result.q) if slot_configs[0].time_aware else result.q[:, 0]
        wall = (time.perf_counter() - started) / len(slots)  # the batch's time, shared out per run
        if bar is not None:
            bar.close()
        for i, (name, config, seed) in enumerate(slots):
            successes = int(sampled.successes[i])
            low, high = wilson_interval(successes, eval_episodes)
            results = {
                "env": "cliff",
                "algo": algo_name(config.family, config.loop_penalty),
                "gamma": float(config.gamma),
                "seed": int(seed),
                "success_rate": successes / eval_episodes,
                "ci_low": low,
                "ci_high": high,
                "eval_episodes": eval_episodes,
                "eval_exploration": "deterministic",
                "mean_episode_length": float(sampled.total_length[i]) / eval_episodes,
                "risky_success_fraction": None,
                "train_episodes": config.episodes,
                "train_frames": int(result.frames[i]),
                "wall_time_s": wall,
                "history": [
                    {"episodes": episodes, "exact_success": float(values[i])} for episodes, values in result.curve
                ],
                **(references or {}).get(float(config.gamma), {}),
                "exact_greedy_success": float(final[i]),
                **tie_robust_figures(tie_robust, i),
                "row": name,
                "engine": "torchrl_lp.tabular",
                "config": dataclasses.asdict(config),
                "train_success": float(result.train_successes[i]) / config.episodes,
                "loop_rate": float(result.loop_rate[i]),
                "greedy_policy": None if config.time_aware else result.policy[i, 0].tolist(),
                "q_table": tables[i].tolist(),
                "provenance": provenance,
            }
            written.append(
                write_published(Path(out_dir) / name / SEED_FILE.format(seed=seed), results, dumps=compact_json)
            )
    return written


def compact_json(results: dict[str, Any]) -> str:
    """A seed's file as small JSON: one key per line, tables on one line at full precision, the learning curve thinned
    to at most :data:`HISTORY_POINTS` points (the last kept).

    Examples:
        >>> print(
        ...     compact_json(
        ...         {"row": "r", "q_table": [[0.1 + 0.2, 1.0]], "history": [{"episodes": 50, "exact_success": 0.5}]}
        ...     )
        ... )
        {
        "row": "r",
        "q_table": [[0.30000000000000004, 1.0]],
        "history": [{"episodes": 50, "exact_success": 0.5}]
        }
    """
    results = dict(results)
    history = results.get("history") or []
    if len(history) > HISTORY_POINTS:
        stride = -(-len(history) // HISTORY_POINTS)
        kept = history[stride - 1 :: stride]
        results["history"] = kept if kept[-1] is history[-1] else [*kept, history[-1]]
    lines = [f"{json.dumps(key)}: {json.dumps(value)}" for key, value in results.items()]
    return "{\n" + ",\n".join(lines) + "\n}"


def summarise(out_dir: str | Path, rows: Iterable[str] | None = None) -> list[dict[str, Any]]:
    """Per row: seeds, the mean exact greedy success under the worst tie-break (``exact_greedy_success_worst``) with
    a 95 % interval across seeds, its worst seed and seeds >= 0.99, the fragile seeds (worst and best tie-break
    differ), the sampled success mean and the frames per run.

    Raises:
        ValueError: a seed file without the tie-robust figures (:data:`NO_TIE_ROBUST_ERR`).
    """
    out_dir = Path(out_dir)
    names = sorted(p.name for p in out_dir.iterdir() if p.is_dir()) if rows is None else list(rows)
    summary = []
    for name in names:
        runs = load_row(out_dir / name)
        if not runs:
            continue
        for run in runs:
            if WORST not in run or BEST not in run:
                raise ValueError(NO_TIE_ROBUST_ERR.format(row=name, seed=run.get("seed"), keys=[WORST, BEST]))
        exact = [r[WORST] for r in runs]
        low, high = bootstrap_interval(exact)
        summary.append(
            {
                "row": name,
                "seeds": len(runs),
                "exact_mean": sum(exact) / len(exact),
                "exact_low": low,
                "exact_high": high,
                "worst": min(exact),
                "at_least_0.99": sum(v >= 0.99 for v in exact),
                "fragile": sum(r[WORST] != r[BEST] for r in runs),
                "sampled_mean": sum(r["success_rate"] for r in runs) / len(runs),
                "loop_rate": sum(r["loop_rate"] for r in runs) / len(runs),
                "frames": sum(r["train_frames"] for r in runs) / len(runs),
            }
        )
    return summary


def format_summary(summary: list[dict[str, Any]]) -> str:
    """A markdown table of :func:`summarise` rows.

    Examples:
        >>> print(format_summary([{"row": "ql_gamma0.9_eps0.3_ep1000", "seeds": 2, "exact_mean": 0.8, "exact_low": 0.7,
        ...     "exact_high": 0.9, "worst": 0.6561, "at_least_0.99": 1, "fragile": 0, "sampled_mean": 0.79,
        ...     "loop_rate": 0.3, "frames": 9000}]))  # doctest: +NORMALIZE_WHITESPACE
        | row | seeds | exact greedy success, worst tie-break (95 % CI) | worst seed | seeds >= 0.99 | fragile seeds
        | sampled | loop rate | frames/run |
        | --- | --- | --- | --- | --- | --- | --- | --- | --- |
        | ql_gamma0.9_eps0.3_ep1000 | 2 | 0.800 [0.700, 0.900] | 0.656 | 1 | 0 | 0.790 | 0.30 | 9000 |
    """
    lines = [
        "| row | seeds | exact greedy success, worst tie-break (95 % CI) | worst seed | seeds >= 0.99 | fragile seeds "
        "| sampled | loop rate | frames/run |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in summary:
        lines.append(
            f"| {r['row']} | {r['seeds']} | {r['exact_mean']:.3f} [{r['exact_low']:.3f}, {r['exact_high']:.3f}] | "
            f"{r['worst']:.3f} | {r['at_least_0.99']} | {r['fragile']} | "
            f"{r['sampled_mean']:.3f} | {r['loop_rate']:.2f} | {r['frames']:.0f} |"
        )
    return "\n".join(lines)

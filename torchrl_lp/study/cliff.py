"""The cliff study over seeds with the tabular engine: its rows, one ``results.json``-like file per (row, seed), and a
summary table.

A row's name is ``<algo>[_<variant>...]_gamma<g>_eps<e>_ep<episodes>`` (``algo`` as in ``recipes/conf/algo``: ``ql``,
``ql_lp``, ``mc``, ``mc_lp``); the variants name what differs from Algorithm 1's defaults: the update rule when it is
``episode_mean`` (``mean``), ``time`` (time-aware table), ``greedy`` (LP on greedy loops only), ``decay`` (epsilon
decaying to 0), ``living<c>``, ``revisit<c>``, ``lr<lr>`` when the rate is not the family's default. Each seed's file
holds the keys of the recipe path's ``results.json`` (``training/loop.py: finish``) plus ``"row"`` and the engine's
``config`` (a :class:`~torchrl_lp.tabular.engine.TabularConfig` as a dict; with the task's keys of
:func:`cliff_references`, it identifies the run), so one report reads both; files are written by the published-run
writer of the recipe path (:func:`~torchrl_lp.study.sweep.write_published`).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import torch

from torchrl_lp.analysis import exact_references
from torchrl_lp.evaluation import mean_interval, wilson_interval
from torchrl_lp.tabular.engine import STRUCTURAL_FIELDS, TabularConfig, evaluate_sampled, exact_greedy_success, train_slots
from torchrl_lp.study.sweep import write_published

__all__ = ["DEFAULT_LR", "ROW_SETS", "cliff_references", "demo_rows", "compact_json", "format_summary", "load_row", "row_name", "run_rows", "search_rows", "study_rows", "summarise"]

#: The paper's Table 2: QL 0.1, MC 0.01.
DEFAULT_LR = {"ql": 0.1, "mc": 0.01}
RESULT_NAME = "seed{seed}.json"
HISTORY_POINTS = 50  # the learning curve (exact greedy success) is logged at most this many times, at least every 50 episodes
Q_DECIMALS = 6  # stored Q-tables are rounded (the exact success is computed before, from the full table)


def _number(value: float) -> str:
    return f"{value:g}" if value != int(value) or value < 1 else f"{float(value):.1f}"


def row_name(config: TabularConfig) -> str:
    """The row's directory name under ``docs/runs/cliff/``.

    Examples:
        >>> row_name(TabularConfig(family="ql", loop_penalty=True, update="episode_mean", episodes=10000))
        'ql_lp_mean_gamma1.0_eps0.3_ep10000'
        >>> row_name(TabularConfig(family="ql", time_aware=True, living_penalty=0.01, gamma=0.9))
        'ql_time_living0.01_gamma0.9_eps0.3_ep1000'
    """
    parts = [config.family + ("_lp" if config.loop_penalty else "")]
    if config.update == "episode_mean":
        parts.append("mean")
    if config.time_aware:
        parts.append("time")
    if config.loop_penalty and config.loop_mask_actions == "greedy":
        parts.append("greedy")
    if config.epsilon_decay_episodes:
        parts.append("decay")
    if config.living_penalty:
        parts.append(f"living{config.living_penalty:g}")
    if config.revisit_penalty:
        parts.append(f"revisit{config.revisit_penalty:g}")
    if config.lr != DEFAULT_LR[config.family]:
        parts.append(f"lr{config.lr:g}")
    if config.envs_per_update != 1:
        parts.append(f"envs{config.envs_per_update}")
    return "_".join(parts) + f"_gamma{_number(config.gamma)}_eps{config.epsilon:g}_ep{config.episodes}"


def cliff_references(layout, *, p_slip: float, max_steps: int, gamma: float) -> dict[str, Any]:
    """The fixed keys of a cliff run's file: the task (layout, ``p_slip``, ``max_steps``: with the file's ``config``,
    ``seed`` and ``eval_episodes``, what identifies the run) and the oracle's yardsticks
    (:func:`torchrl_lp.analysis.exact_references`, the keys the recipe path writes).

    Examples:
        >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT
        >>> refs = cliff_references(DEFAULT_LAYOUT, p_slip=0.1, max_steps=30, gamma=0.9)
        >>> refs["p_slip"], refs["max_steps"], refs["optimal_success_rate"], round(refs["discounted_optimal_success"], 4)
        (0.1, 30, 1.0, 0.9373)
    """
    return {"layout": layout, "p_slip": float(p_slip), "max_steps": int(max_steps),
            **exact_references(layout, gamma=gamma, p_slip=p_slip, max_steps=max_steps)}


def _config(family: str, episodes: int, epsilon: float = 0.3, **kwargs) -> TabularConfig:
    kwargs.setdefault("lr", DEFAULT_LR[family])
    if kwargs.pop("decay", False):
        kwargs["epsilon_decay_episodes"] = episodes
    return TabularConfig(family=family, episodes=episodes, epsilon=epsilon, **kwargs)


def study_rows(budgets: Sequence[int] = (1000, 10000), sweep_epsilons: Sequence[float] = (0.05, 0.1),
               best_baseline: dict[str, Any] | None = None) -> list[TabularConfig]:
    """The rows of issue 12 item 3: at epsilon 0.3 every baseline and LP variant under each budget (both update rules
    for QL-LP, QL gamma 0.9 and MC/MC-LP), then the epsilon sweep for QL-LP, its variants and ``best_baseline``
    (keyword arguments of :class:`TabularConfig` without ``family``/``episodes``; default time-aware QL)."""
    best_baseline = {"family": "ql", "time_aware": True} if best_baseline is None else best_baseline
    lp_rows = [dict(family="ql", loop_penalty=True), dict(family="ql", loop_penalty=True, loop_mask_actions="greedy"),
               dict(family="ql", loop_penalty=True, decay=True), dict(family="ql", loop_penalty=True, time_aware=True)]
    rows = []
    for episodes in budgets:
        main = [dict(family="ql", gamma=g) for g in (1.0, 0.999, 0.99, 0.9, 0.6)]
        main += lp_rows
        main += [dict(family="ql", time_aware=True), dict(family="mc"), dict(family="mc", loop_penalty=True),
                 dict(family="ql", living_penalty=0.01), dict(family="ql", revisit_penalty=0.01)]
        main += [dict(family="ql", loop_penalty=True, update="episode_mean"), dict(family="ql", gamma=0.9, update="episode_mean"),
                 dict(family="mc", update="episode_mean"), dict(family="mc", loop_penalty=True, update="episode_mean")]
        rows += [_config(episodes=episodes, **row) for row in main]
        for epsilon in sweep_epsilons:
            rows += [_config(episodes=episodes, epsilon=epsilon, **row) for row in (*lp_rows, best_baseline)]
    return rows


def _batch_key(config: TabularConfig) -> tuple:
    return tuple(getattr(config, name) for name in STRUCTURAL_FIELDS) + ((config.gamma,) if config.family == "mc" else ())


def demo_rows(episodes: int = 1000) -> list[TabularConfig]:
    """``make demo``'s rows: QL at gamma 0.6, 0.9 and 1, QL-LP, time-aware QL, MC and MC-LP (Algorithm 1's rule)."""
    rows = [dict(family="ql", gamma=g) for g in (0.6, 0.9, 1.0)]
    rows += [dict(family="ql", loop_penalty=True), dict(family="ql", time_aware=True), dict(family="mc"), dict(family="mc", loop_penalty=True)]
    return [_config(episodes=episodes, **row) for row in rows]


#: The row sets of ``recipes/study_cliff.py --rows``.
ROW_SETS = {"study": study_rows, "search": lambda budgets, _epsilons: search_rows(budgets),
            "demo": lambda budgets, _epsilons: [r for b in budgets for r in demo_rows(b)]}


def search_rows(budgets: Sequence[int] = (1000, 10000)) -> list[TabularConfig]:
    """Rows beyond the issue's list, in search of a method at 0.99 on every seed: Monte-Carlo (the best baseline at
    1000 episodes) at the QL rate, time-aware, and with epsilon decaying to 0."""
    rows = []
    for episodes in budgets:
        rows += [_config("mc", episodes, lr=0.1), _config("mc", episodes, loop_penalty=True, lr=0.1),
                 _config("mc", episodes, time_aware=True), _config("mc", episodes, time_aware=True, lr=0.1),
                 _config("mc", episodes, lr=0.1, decay=True), _config("mc", episodes, loop_penalty=True, lr=0.1, decay=True),
                 _config("mc", episodes, time_aware=True, lr=0.1, decay=True), _config("ql", episodes, time_aware=True, decay=True)]
    return rows


def run_rows(mdp, configs: Iterable[TabularConfig], seeds: Sequence[int], out_dir: str | Path, *, references: dict[float, dict[str, Any]] | None = None,
             eval_episodes: int = 1000, progress=None) -> list[Path]:
    """Trains and evaluates every (row, seed) whose file is missing and writes ``<out_dir>/<row>/seed<k>.json``; rows
    that share the program's shape (:data:`~torchrl_lp.tabular.engine.STRUCTURAL_FIELDS`) run in one batch. Returns
    the files written.

    Args:
        mdp: the :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`.
        configs: the rows.
        seeds: the seeds of every row.
        out_dir: e.g. ``docs/runs/cliff``.

    Keyword Args:
        references: ``gamma -> dict`` of fixed keys added to every file of that gamma (the cliff's ``layout``,
            ``optimal_success_rate``, ``discounted_optimal_success``), or None.
        eval_episodes: sampled greedy episodes per seed (the recipe path's ``eval.final_episodes``).
        progress: a tqdm factory ``(total, desc) -> bar``, or None.
    """
    pending: dict[tuple, list[tuple[TabularConfig, int]]] = {}
    for config in configs:
        row_dir = Path(out_dir) / row_name(config)
        for seed in seeds:
            if not (row_dir / RESULT_NAME.format(seed=seed)).is_file():
                pending.setdefault(_batch_key(config), []).append((config, seed))
    written = []
    for slots in pending.values():
        slot_configs, slot_seeds = [c for c, _ in slots], [s for _, s in slots]
        rows = sorted({row_name(c) for c in slot_configs})
        bar = progress(slot_configs[0].episodes, f"{len(rows)} rows x {len(slot_seeds) // len(rows)} seeds") if progress is not None else None
        started = time.perf_counter()
        exact = lambda policy: exact_greedy_success(mdp, policy)  # noqa: E731
        curve_every = max(50, slot_configs[0].episodes // HISTORY_POINTS)
        result = train_slots(mdp, slot_configs, slot_seeds, exact_success=exact, curve_every=curve_every, progress=bar)
        sampled = evaluate_sampled(mdp, result.policy, result.seeds, episodes=eval_episodes)
        final = exact(result.policy)
        wall = (time.perf_counter() - started) / len(slots)  # the batch's time, shared out per run
        if bar is not None:
            bar.close()
        for i, (config, seed) in enumerate(slots):
            successes = int(sampled.successes[i])
            low, high = wilson_interval(successes, eval_episodes)
            results = {
                "env": "cliff", "algo": config.family + ("_lp" if config.loop_penalty else ""), "gamma": float(config.gamma),
                "seed": int(seed), "success_rate": successes / eval_episodes, "ci_low": low, "ci_high": high,
                "eval_episodes": eval_episodes, "eval_exploration": "deterministic",
                "mean_episode_length": float(sampled.total_length[i]) / eval_episodes, "risky_success_fraction": None,
                "train_episodes": config.episodes, "train_frames": int(result.frames[i]), "wall_time_s": wall,
                "history": [{"episodes": episodes, "exact_success": float(values[i])} for episodes, values in result.curve],
                **(references or {}).get(float(config.gamma), {}),
                "exact_greedy_success": float(final[i]),
                "row": row_name(config), "engine": "torchrl_lp.tabular", "config": dataclasses.asdict(config),
                "train_success": float(result.train_successes[i]) / config.episodes, "loop_rate": float(result.loop_rate[i]),
                "greedy_policy": None if config.time_aware else result.policy[i, 0].tolist(),
                "q_table": None if config.time_aware else result.q[i, 0].tolist(),
            }
            written.append(write_published(Path(out_dir) / row_name(config) / RESULT_NAME.format(seed=seed), results, dumps=compact_json))
    return written


def compact_json(results: dict[str, Any]) -> str:
    """A seed's file as small JSON: one key per line, tables on one line, Q-values rounded to :data:`Q_DECIMALS`, the
    learning curve thinned to at most :data:`HISTORY_POINTS` points (the last kept).

    Examples:
        >>> print(compact_json({"row": "r", "q_table": [[0.12345678, 1.0]], "history": [{"episodes": 50, "exact_success": 0.5}]}))
        {
        "row": "r",
        "q_table": [[0.123457, 1.0]],
        "history": [{"episodes": 50, "exact_success": 0.5}]
        }
    """
    results = dict(results)
    if results.get("q_table") is not None:
        results["q_table"] = [[round(v, Q_DECIMALS) for v in row] for row in results["q_table"]]
    history = results.get("history") or []
    if len(history) > HISTORY_POINTS:
        stride = -(-len(history) // HISTORY_POINTS)
        kept = history[stride - 1 :: stride]
        results["history"] = kept if kept[-1] is history[-1] else [*kept, history[-1]]
    lines = [f"{json.dumps(key)}: {json.dumps(value)}" for key, value in results.items()]
    return "{\n" + ",\n".join(lines) + "\n}"


def load_row(row_dir: str | Path) -> list[dict[str, Any]]:
    """Every seed's results of one row, by seed."""
    files = sorted(Path(row_dir).glob("seed*.json"), key=lambda p: int(p.stem.removeprefix("seed")))
    return [json.loads(p.read_text()) for p in files]


def summarise(out_dir: str | Path, rows: Iterable[str] | None = None) -> list[dict[str, Any]]:
    """Per row: seeds, mean exact greedy success with a 95 % interval across seeds, worst seed, seeds >= 0.99, the
    sampled success mean and the frames per run."""
    out_dir = Path(out_dir)
    names = sorted(p.name for p in out_dir.iterdir() if p.is_dir()) if rows is None else list(rows)
    summary = []
    for name in names:
        runs = load_row(out_dir / name)
        if not runs:
            continue
        exact = [r["exact_greedy_success"] for r in runs]
        low, high = mean_interval(exact)
        summary.append({
            "row": name, "seeds": len(runs), "exact_mean": sum(exact) / len(exact), "exact_low": low, "exact_high": high,
            "worst": min(exact), "at_least_0.99": sum(v >= 0.99 for v in exact),
            "sampled_mean": sum(r["success_rate"] for r in runs) / len(runs),
            "loop_rate": sum(r["loop_rate"] for r in runs) / len(runs),
            "frames": sum(r["train_frames"] for r in runs) / len(runs),
        })
    return summary


def format_summary(summary: list[dict[str, Any]]) -> str:
    """A markdown table of :func:`summarise` rows.

    Examples:
        >>> print(format_summary([{"row": "ql_gamma0.9_eps0.3_ep1000", "seeds": 2, "exact_mean": 0.8, "exact_low": 0.7,
        ...     "exact_high": 0.9, "worst": 0.6561, "at_least_0.99": 1, "sampled_mean": 0.79, "loop_rate": 0.3, "frames": 9000}]))
        | row | seeds | exact greedy success (95 % CI) | worst seed | seeds >= 0.99 | sampled | loop rate | frames/run |
        | --- | --- | --- | --- | --- | --- | --- | --- |
        | ql_gamma0.9_eps0.3_ep1000 | 2 | 0.800 [0.700, 0.900] | 0.656 | 1 | 0.790 | 0.30 | 9000 |
    """
    lines = ["| row | seeds | exact greedy success (95 % CI) | worst seed | seeds >= 0.99 | sampled | loop rate | frames/run |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in summary:
        lines.append(f"| {r['row']} | {r['seeds']} | {r['exact_mean']:.3f} [{r['exact_low']:.3f}, {r['exact_high']:.3f}] | {r['worst']:.3f} | "
                     f"{r['at_least_0.99']} | {r['sampled_mean']:.3f} | {r['loop_rate']:.2f} | {r['frames']:.0f} |")
    return "\n".join(lines)

"""The study's report, from the published runs alone (:mod:`torchrl_lp.study.published`): ``docs/results.md``, per env
its rows' table (:func:`summarise_rows`, :func:`rows_table`), learning-curve bands
(:func:`torchrl_lp.study.figures.plot_row_bands`) and the claims of :mod:`torchrl_lp.study.claims` judged by
:data:`VERDICT_RULE` (:func:`judge_claim`); and the README's reproduction-status table (:func:`write_status`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torchrl_lp.plotting.grid import plot_value_heatmap
from torchrl_lp.study.claims import CLAIMS, Claim
from torchrl_lp.study.figures import plot_row_bands
from torchrl_lp.study.published import run_success, seed_interval
from torchrl_lp.study.rows import ROWS

__all__ = ["judge_claim", "rows_table", "status_table", "summarise_rows", "write_results_markdown", "write_status"]


# -- The study's report (docs/results.md) and the README's reproduction status, from published runs alone -------------

VERDICTS = ("does not hold", "partly holds", "holds")  # worst to best
NOT_RUN = "not run yet"
TOO_FEW_SEEDS = "too few seeds"
STATUS_START, STATUS_END = "<!-- status:start -->", "<!-- status:end -->"
MARKERS_ERR = (
    "{path} has no reproduction-status block: put the markers {start} and {end} (each on its own line) where the "
    "table goes."
)
VERDICT_RULE = (
    "A claim \"A beats B\" **holds** when A's 95 % interval across seeds lies entirely above B's, **partly holds** "
    "when A's mean is higher but the intervals overlap, and **does not hold** when A's mean is not higher; a claim "
    'against several rows takes its worst verdict. "Reaches the optimum" holds when every seed is within 0.01 of the '
    "exact optimum, partly when the mean is, and does not otherwise. A claim with a row of a single seed (no interval) "
    "reads **too few seeds**."
)


def summarise_rows(runs: list[dict[str, Any]], env: str) -> list[dict[str, Any]]:
    """One summary per row of ``env`` that has runs (table order, then rows of other producers by name).

    Examples:
        >>> runs = [{"env": "doom", "row": "mc_lp", "seed": s, "success_rate": p} for s, p in enumerate([0.5, 0.7])]
        >>> row = summarise_rows(runs, "doom")[0]
        >>> row["seeds"], round(row["mean"], 2), [round(v, 2) for v in row["per_seed"]]
        (2, 0.6, [0.5, 0.7])
    """
    names = [r["row"] for r in runs if r["env"] == env]
    order = [n for n in ROWS.get(env, {}) if n in names] + sorted(set(names) - set(ROWS.get(env, {})))
    out = []
    for name in order:
        rows = sorted((r for r in runs if r["env"] == env and r["row"] == name), key=lambda r: r["seed"])
        values = [run_success(r) for r in rows]
        low, high = seed_interval(values)
        spec = ROWS.get(env, {}).get(name)

        def mean_of(key, rows=rows):
            present = [r[key] for r in rows if r.get(key) is not None]
            return float(np.mean(present)) if present else None

        engine = rows[0].get("engine")
        what = spec.what if spec else rows[0].get("what") or (f"`{engine}` (see its row name)" if engine else "")
        out.append(
            {
                "row": name,
                "what": what,
                "seeds": len(rows),
                "seed_ids": [r["seed"] for r in rows],
                "per_seed": values,
                "mean": float(np.mean(values)),
                "low": low,
                "high": high,
                "worst": min(values),
                "exact": any(r.get("exact_greedy_success") is not None for r in rows),
                "optimum": rows[0].get("optimal_success_rate"),
                "episodes": mean_of("train_episodes"),
                "frames": mean_of("train_frames"),
                "wall_s": mean_of("wall_time_s"),
            }
        )
    return out


def _num(value, spec=".3f", missing="-"):
    return missing if value is None or (isinstance(value, float) and math.isnan(value)) else format(value, spec)


def _interval(row: dict[str, Any]) -> str:
    return f"[{_num(row['low'])}, {_num(row['high'])}]" if row["seeds"] > 1 else "- (1 seed)"


def _figure(name: str, row: dict[str, Any]) -> str:
    """A row's figure in a claim: its mean, interval and seed count."""
    if row["seeds"] == 1:
        return f"`{name}` {_num(row['mean'])} (1 seed)"
    return f"`{name}` {_num(row['mean'])} {_interval(row)} ({row['seeds']} seeds)"


def rows_table(rows: list[dict[str, Any]]) -> str:
    """A markdown table of :func:`summarise_rows` rows."""
    header = [
        "row",
        "what it runs",
        "seeds",
        "success, mean",
        "95 % interval across seeds",
        "per seed",
        "exact optimum",
        "training episodes",
        "frames / run",
        "wall s / run",
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        lines.append(
            "| "
            + " | ".join(
                [
                    f"`{r['row']}`",
                    r["what"],
                    str(r["seeds"]),
                    _num(r["mean"]) + (" (exact)" if r["exact"] else ""),
                    _interval(r),
                    ", ".join(_num(v) for v in r["per_seed"]),
                    _num(r["optimum"], ".4f", "unknown"),
                    _num(r["episodes"], ",.0f"),
                    _num(r["frames"], ",.0f"),
                    _num(r["wall_s"], ".0f"),
                ]
            )
            + " |"
        )
    return "\n".join(lines)


def _beats(a: dict[str, Any], b: dict[str, Any]) -> int:
    return 0 if a["mean"] <= b["mean"] else 2 if a["low"] > b["high"] else 1


def judge_claim(claim: Claim, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The verdict of ``claim`` on the summaries ``rows`` (:data:`VERDICT_RULE`), with the figures it rests on.

    Examples:
        >>> rows = [
        ...     {"row": "mc_lp", "mean": 0.9, "low": 0.85, "high": 0.95, "seeds": 5, "per_seed": [0.9] * 5,
        ...      "optimum": None},
        ...     {"row": "mc_gamma1.0", "mean": 0.5, "low": 0.4, "high": 0.6, "seeds": 5, "per_seed": [0.5] * 5,
        ...      "optimum": None},
        ... ]
        >>> judge_claim(Claim("doom", "MC-LP beats MC", "mc_lp", ("mc_gamma1.0",)), rows)["verdict"]
        'holds'
    """
    by_name = {r["row"]: r for r in rows}
    chosen = [claim.row, *claim.baselines]
    missing = [name for name in chosen if name not in by_name]
    if missing:
        return {"verdict": NOT_RUN, "figures": "missing rows: " + ", ".join(f"`{n}`" for n in missing)}
    row, baselines = by_name[chosen[0]], chosen[1:]
    figures = [_figure(chosen[0], row)]
    if baselines:
        level = min(_beats(row, by_name[b]) for b in baselines)
        figures += [_figure(b, by_name[b]) for b in baselines]
    else:
        optimum = row["optimum"]
        if optimum is None:
            return {"verdict": NOT_RUN, "figures": "no exact optimum known"}
        level = 2 if all(v >= optimum - 0.01 for v in row["per_seed"]) else 1 if row["mean"] >= optimum - 0.01 else 0
        figures.append(f"worst seed {_num(row['worst'])}, optimum {_num(optimum, '.4f')}")
    too_few = min(by_name[name]["seeds"] for name in chosen) < 2
    return {"verdict": TOO_FEW_SEEDS if too_few else VERDICTS[level], "figures": "; ".join(figures)}


HEATMAP_ROWS = (
    "ql_gamma0.6",
    "ql_gamma1.0",
    "ql_lp_gamma1.0",
)  # the paper's Fig. 9, seed 0 (q_values_<algo>_gamma<gamma>.png)


def write_results_markdown(
    runs: list[dict[str, Any]], path: str | Path, *, machine: str
) -> tuple[Path, list[dict[str, Any]]]:
    """``path`` (``docs/results.md``) from published runs alone: per env its rows' table, learning-curve bands and the
    paper's claims judged by :data:`VERDICT_RULE`; the figures go next to it. Returns the path and every claim's
    verdict."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [
        "# Results",
        "",
        "Generated by `python recipes/reproduce.py --aggregate-only` from the published runs in "
        f"`runs/<env>/<row>/seed<k>.json` (do not edit by hand). Machine of the last sweep: {machine}.",
        "",
        "Success of a run: the exact success probability of its greedy policy where the env has an exact model (the "
        "cliff's tabular rows, marked *exact*), else its final greedy evaluation (1000 episodes). The interval is a "
        "Student-t 95 % interval of the mean over seeds, clipped to [0, 1]. Frames / run: the training transitions "
        "learnt from. On the cliff, the rows named `<algo>[_<variant>...]_gamma<g>` (`ql_lp_gamma1.0`, `mc_gamma1.0`, "
        "...) run through `recipes/train.py` on a few seeds, a check of the recipe path; the study's rows, which pin "
        "their exploration and budget (`<algo>[_<variant>...]_gamma<g>_eps<epsilon>_ep<episodes>`), run through the "
        "seed-batched tabular engine (`torchrl_lp.tabular`).",
        "",
        "Verdicts: " + VERDICT_RULE,
        "",
    ]
    verdicts = []
    envs = [e for e in ROWS if any(r["env"] == e for r in runs)] + sorted({r["env"] for r in runs} - set(ROWS))
    for env in envs:
        rows = summarise_rows(runs, env)
        figure = plot_row_bands(runs, env, rows, path.parent / f"results_{env}.png")
        best = max(rows, key=lambda r: r["mean"])
        lines += [
            f"## {env}",
            "",
            rows_table(rows),
            "",
            f"Best row: `{best['row']}`, mean {_num(best['mean'])}, worst seed {_num(best['worst'])} "
            f"({best['seeds']} seeds).",
            "",
            f"![{env} learning curves]({figure.name})",
            "",
            f"### {env}: the paper's claims",
            "",
            "| claim | verdict | figures |",
            "|---|---|---|",
        ]
        for claim in (c for c in CLAIMS if c.env == env):
            judged = judge_claim(claim, rows)
            verdicts.append({"claim": claim.text, "env": env, **judged})
            lines.append(f"| {claim.text} | {judged['verdict']} | {judged['figures']} |")
        if env == "cliff":
            for name in HEATMAP_ROWS:
                run = next(
                    (
                        r
                        for r in runs
                        if r["env"] == env
                        and r["row"] == name
                        and r["seed"] == 0
                        and r.get("q_table")
                        and r.get("layout")
                    ),
                    None,
                )
                if run is not None:
                    heatmap = plot_value_heatmap(
                        run["layout"],
                        torch.tensor(run["q_table"]),
                        path.parent / f"q_values_{run['algo']}_gamma{run['gamma']}.png",
                        show_q_values=True,
                        title=f"{name}, seed 0",
                    )
                    lines += ["", f"![{name} Q-values, seed 0]({heatmap.name})"]
        lines.append("")
    path.write_text("\n".join(lines))
    return path, verdicts


def status_table(verdicts: list[dict[str, Any]], link: str) -> str:
    """The README's short "reproduction status" table: claim, env, verdict, figures, link."""
    lines = ["| claim | env | status | figures | details |", "|---|---|---|---|---|"]
    lines += [
        f"| {v['claim']} | {v['env']} | {v['verdict']} | {v['figures']} | [{v['env']}]({link}#{v['env']}) |"
        for v in verdicts
    ]
    return "\n".join(lines)


def write_status(readme: str | Path, verdicts: list[dict[str, Any]], *, link: str = "docs/results.md") -> Path:
    """Replaces what lies between ``<!-- status:start -->`` and ``<!-- status:end -->`` in ``readme`` by
    :func:`status_table` (the markers stay; the rest of the file is untouched)."""
    readme = Path(readme)
    text = readme.read_text()
    start, end = text.find(STATUS_START), text.find(STATUS_END)
    if start < 0 or end < start:
        raise ValueError(MARKERS_ERR.format(path=readme, start=STATUS_START, end=STATUS_END))
    body = f"{STATUS_START}\n{status_table(verdicts, link)}\n"
    readme.write_text(text[:start] + body + text[end:])
    return readme

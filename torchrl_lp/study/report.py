"""The study's report, from the published runs alone (:mod:`torchrl_lp.study.published`) and the claims file
(:mod:`torchrl_lp.study.claims`): ``docs/results.md`` (the claims and their verdicts per env, one figure per env, then
every row's table), ``docs/results_recipe_path.md`` (the cliff's few-seed checks of the recipe path) and the README's
reproduction-status table. :func:`write_report` writes all three, :func:`cliff_study_page` the cliff engine study's
own tables and figures (``docs/runs/cliff/README.md``); the same files always give the same text.

How a claim is judged (:func:`judge_claims`): its test (``permutation``, ``fisher_optimum``, ``every_seed_optimum``,
:mod:`torchrl_lp.evaluation.significance`) on the per-seed figures of its rows, Holm's correction over the env's claims
that have a p-value, and one of :data:`VERDICTS`. Every claim is judged before anything is written, so a run file that
lacks a key a claim needs stops the report with the file's name, and no page is left half written.
"""

from __future__ import annotations

import math
import os
from collections import Counter
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torchrl_lp.evaluation import bootstrap_interval, fisher_exact_test, holm_adjust, permutation_test
from torchrl_lp.mdp.finite_mdp import FiniteMDP
from torchrl_lp.plotting.grid import plot_value_heatmap
from torchrl_lp.study.claims import Claim, ClaimSet, load_claims
from torchrl_lp.study.cliff import format_summary, summarise
from torchrl_lp.study.figures import plot_row_bands, write_study_figures
from torchrl_lp.study.published import load_runs, run_success
from torchrl_lp.study.rows import ROWS, Row, row_name

__all__ = [
    "VERDICTS",
    "judge_claims",
    "rows_table",
    "status_table",
    "summarise_rows",
    "cliff_study_page",
    "write_report",
    "write_status",
]

HOLDS, REFUTED, NOT_SHOWN, NO_TEST = "holds", "refuted", "not shown", "no test"
VERDICTS = (HOLDS, REFUTED, NOT_SHOWN, NO_TEST)
NOT_RUN = "not run yet"  # a claim whose rows have no published runs yet: no verdict
STATUS_START, STATUS_END = "<!-- status:start -->", "<!-- status:end -->"
RESULTS_PAGE, RECIPE_PATH_PAGE = "results.md", "results_recipe_path.md"
MARKERS_ERR = (
    "{path} has no reproduction-status block: put the markers {start} and {end} (each on its own line) where the "
    "table goes."
)
RUN_KEY_ERR = (
    "runs/{env}/{row}/seed{seed}.json lacks {key!r}, which claim {claim!r} needs ({why}): rerun or republish it; "
    "no report was written."
)
OPTIMA_ERR = "Claim {claim!r}: the runs of {row!r} disagree on optimal_success_rate ({optima}); they are not one task."
VERDICT_RULE = (
    "Each claim names its test in the claims file, fixed before the runs it is judged on. **holds**: significant in "
    'the claimed direction at the family-wise level alpha (Holm"s correction over the env"s claims that have a '
    "p-value); **refuted**: significant in the other direction; **not shown**: neither; **no test**: the two rows "
    "learned the same greedy behaviour on every seed, or no seed of either row can be told from another. A claim that"
    " every seed reaches the optimum holds when every seed lies within the tolerance of the exact optimum and is "
    "refuted by any seed that does not (no p-value)."
)


# -- Per-seed figures ---------------------------------------------------------------------------------------------


def _metric(run: dict[str, Any], metric: str) -> float | None:
    """A run's figure for a claim: its success (:func:`~torchrl_lp.study.published.run_success`, the worst-case
    tie-break where exact) or the share of its successes through the risk area (None: no success to share)."""
    if metric == "success":
        return run_success(run)
    value = run.get(metric)
    return None if value is None else float(value)


def _fragile(run: dict[str, Any]) -> bool:
    """The seed's exact success depends on how ties among near-equal Q-values are broken."""
    worst, best = run.get("exact_greedy_success_worst"), run.get("exact_greedy_success_best")
    return worst is not None and worst != best


def _behaviour(run: dict[str, Any], metric: str) -> tuple:
    """What a seed's greedy behaviour shows in its file: two seeds with equal tuples acted alike on every evaluated
    episode as far as the files can tell (the greedy policy where stored, else success and episode lengths)."""
    policy = run.get("greedy_policy")
    return (
        _metric(run, metric),
        tuple(policy) if policy is not None else None,
        run.get("success_rate"),
        run.get("mean_episode_length"),
    )


def _provenance(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The commits a row's seeds ran at (short hashes with counts), the seeds without provenance and those made
    from a dirty tree."""
    commits = Counter(r["provenance"]["commit"][:7] for r in runs if r.get("provenance", {}).get("commit"))
    return {
        "commits": dict(sorted(commits.items())),
        "missing": sum(not r.get("provenance") for r in runs),
        "dirty": sum(bool(r.get("provenance", {}).get("dirty")) for r in runs),
    }


def _provenance_text(provenance: dict[str, Any]) -> str:
    parts = [f"`{c}` ({n})" if len(provenance["commits"]) > 1 else f"`{c}`" for c, n in provenance["commits"].items()]
    flags = []
    if len(provenance["commits"]) > 1:
        flags.append("**mixed commits**")
    if provenance["missing"]:
        flags.append(f"**no provenance: {provenance['missing']} seeds**")
    if provenance["dirty"]:
        flags.append(f"**dirty tree: {provenance['dirty']} seeds**")
    return ", ".join(parts + flags) or "-"


def summarise_rows(runs: list[dict[str, Any]], env: str, *, tolerance: float = 0.01) -> list[dict[str, Any]]:
    """One summary per row of ``env`` that has runs (the registry's order, then other rows by name): per-seed
    success (the worst-case tie-break where exact), its bootstrap interval, the seeds whose success depends on a
    tie-break (``fragile``), those within ``tolerance`` of the exact optimum, and where the seeds came from.

    Examples:
        >>> runs = [{"env": "doom", "row": "mc_lp", "seed": s, "success_rate": p} for s, p in enumerate([0.5, 0.7])]
        >>> row = summarise_rows(runs, "doom")[0]
        >>> row["seeds"], round(row["mean"], 2), [round(v, 2) for v in row["per_seed"]], row["provenance"]["missing"]
        (2, 0.6, [0.5, 0.7], 2)
    """
    names = [r["row"] for r in runs if r["env"] == env]
    order = [n for n in ROWS.get(env, {}) if n in names] + sorted(set(names) - set(ROWS.get(env, {})))
    out = []
    for name in order:
        rows = sorted((r for r in runs if r["env"] == env and r["row"] == name), key=lambda r: r["seed"])
        values = [run_success(r) for r in rows]
        low, high = bootstrap_interval(values)
        spec = ROWS.get(env, {}).get(name)
        optimum = rows[0].get("optimal_success_rate")

        def mean_of(key, rows=rows):
            present = [r[key] for r in rows if r.get(key) is not None]
            return float(np.mean(present)) if present else None

        engine = rows[0].get("engine")
        out.append(
            {
                "row": name,
                "what": spec.what
                if spec
                else rows[0].get("what") or (f"`{engine}` (see its row name)" if engine else ""),
                "seeds": len(rows),
                "per_seed": values,
                "mean": float(np.mean(values)),
                "low": low,
                "high": high,
                "worst": min(values),
                "fragile": sum(_fragile(r) for r in rows),
                "exact": any(r.get("exact_greedy_success") is not None for r in rows),
                "optimum": optimum,
                "within_optimum": None if optimum is None else sum(v >= optimum - tolerance for v in values),
                "episodes": mean_of("train_episodes"),
                "frames": mean_of("train_frames"),
                "wall_s": mean_of("wall_time_s"),
                "engine": engine,
                "provenance": _provenance(rows),
            }
        )
    return out


# -- Judging the claims -------------------------------------------------------------------------------------------


def _seed_runs(claim: Claim, runs: list[dict[str, Any]], row: str) -> list[dict[str, Any]]:
    return sorted((r for r in runs if r["env"] == claim.env and r["row"] == row), key=lambda r: r["seed"])


def _require(claim: Claim, runs: list[dict[str, Any]], key: str, why: str) -> None:
    for run in runs:
        if run.get(key) is None and not (key == "risky_success_fraction" and key in run):
            raise ValueError(
                RUN_KEY_ERR.format(env=run["env"], row=run["row"], seed=run["seed"], key=key, claim=claim.id, why=why)
            )


def _optimum(claim: Claim, runs: list[dict[str, Any]]) -> float:
    _require(claim, runs, "optimal_success_rate", "the exact optimum")
    optima = sorted({float(r["optimal_success_rate"]) for r in runs})
    if len(optima) > 1:
        raise ValueError(OPTIMA_ERR.format(claim=claim.id, row=runs[0]["row"], optima=optima))
    return optima[0]


def _figure(name: str, values: Sequence[float], fragile: int = 0) -> str:
    """A row's figure in a claim: its mean, bootstrap interval and seed count (fragile seeds named)."""
    if not values:
        return f"`{name}` (no seed has a value)"
    low, high = bootstrap_interval(values)
    interval = f" [{_num(low)}, {_num(high)}]" if len(values) > 1 else ""
    flagged = f", {fragile} fragile" if fragile else ""
    return f"`{name}` {_num(float(np.mean(values)))}{interval} ({len(values)} seeds{flagged})"


def _test_claim(claim: Claim, by_row: dict[str, list[dict[str, Any]]], tolerance: float) -> dict[str, Any]:
    """One claim's test, before the family's correction: its p-values in the claimed and the other direction (or
    the every-seed outcome), whether the rows can be told apart, and the figures it rests on."""
    row_runs = by_row[claim.row]
    key, why = ("risky_success_fraction", "the route") if claim.metric != "success" else ("success_rate", "success")
    _require(claim, [r for runs in by_row.values() for r in runs], key, why)
    fragile = sum(_fragile(r) for r in row_runs)
    if claim.test == "every_seed_optimum":
        optimum = _optimum(claim, row_runs)
        values = [run_success(r) for r in row_runs]
        within = sum(v >= optimum - tolerance for v in values)
        return {
            "testable": True,
            "every_seed": within == len(values),
            "figures": f"{_figure(claim.row, values, fragile)}; {within} of {len(values)} seeds within {tolerance} of "
            f"the optimum {_num(optimum, '.4f')}; worst seed {_num(min(values))}",
            "test": "every seed within the tolerance",
        }
    base_runs = by_row[claim.baseline]
    base_fragile = sum(_fragile(r) for r in base_runs)
    same_behaviour = [r["seed"] for r in row_runs] == [r["seed"] for r in base_runs] and all(
        _behaviour(a, claim.metric) == _behaviour(b, claim.metric) for a, b in zip(row_runs, base_runs)
    )
    treated = [v for v in (_metric(r, claim.metric) for r in row_runs) if v is not None]
    control = [v for v in (_metric(r, claim.metric) for r in base_runs) if v is not None]
    out = {"figures": f"{_figure(claim.row, treated, fragile)} vs {_figure(claim.baseline, control, base_fragile)}"}
    if claim.metric != "success":
        left_out = len(row_runs) - len(treated) + len(base_runs) - len(control)
        if left_out:
            out["figures"] += f"; {left_out} seeds without a success left out"
    if claim.test == "fisher_optimum":
        optimum = _optimum(claim, row_runs + base_runs)
        treated = [float(v >= optimum - tolerance) for v in treated]
        control = [float(v >= optimum - tolerance) for v in control]
        out["figures"] += (
            f"; within {tolerance} of the optimum: {int(sum(treated))} of {len(treated)} vs "
            f"{int(sum(control))} of {len(control)} seeds"
        )
    if same_behaviour or not treated or not control or len(set(treated + control)) == 1:
        return {**out, "testable": False, "test": claim.test}
    opposite = "less" if claim.alternative == "greater" else "greater"
    if claim.test == "fisher_optimum":
        counts = (int(sum(treated)), len(treated), int(sum(control)), len(control))
        test, name = (lambda side: fisher_exact_test(*counts, alternative=side)), "Fisher exact, one-sided"
    else:
        test, name = (lambda side: permutation_test(treated, control, alternative=side)), "exact permutation, one-sided"
    return {**out, "testable": True, "p": test(claim.alternative), "p_other": test(opposite), "test": name}


def _data_after_claim(claim: Claim, runs: list[dict[str, Any]]) -> str:
    """Whether every run a claim reads started after the claim entered the file."""
    starts = [r.get("provenance", {}).get("started_at") for r in runs]
    if any(s is None for s in starts):
        return f"{sum(s is None for s in starts)} of {len(starts)} runs without provenance"
    before = sum(datetime.fromisoformat(s) < claim.added for s in starts)
    return "all after the claim" if not before else f"**{before} of {len(starts)} runs before the claim**"


def judge_claims(claims: ClaimSet, runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every claim of ``claims`` judged on ``runs`` (:data:`VERDICT_RULE`), in the file's order: its verdict, test,
    raw and Holm-adjusted p-value (None for the every-seed test and claims without a test), figures, and whether its
    runs postdate it. A claim whose rows have no runs reads :data:`NOT_RUN`.

    Raises:
        ValueError: a run that lacks a key a claim needs (:data:`RUN_KEY_ERR`), or rows of one claim on different
            optima.

    Examples:
        >>> from torchrl_lp.study.claims import ClaimSet, load_claims
        >>> claim = next(c for c in load_claims().claims if c.id == "doom-mclp-vs-mc")
        >>> runs = [
        ...     {"env": "doom", "row": row, "seed": s, "success_rate": p, "mean_episode_length": 20.0 + s}
        ...     for row, base in (("mc_lp_gamma1.0", 0.9), ("mc_gamma1.0", 0.5)) for s, p in enumerate([base] * 5)
        ... ]
        >>> judged = judge_claims(ClaimSet(alpha=0.05, optimum_tolerance=0.01, claims=(claim,)), runs)[0]
        >>> judged["verdict"], round(judged["p"], 4)  # 1 of the C(10, 5) = 252 labellings is as extreme
        ('holds', 0.004)
    """
    judged = []
    for claim in claims.claims:
        by_row = {row: _seed_runs(claim, runs, row) for row in claim.rows}
        missing = [row for row, seeds in by_row.items() if not seeds]
        entry = {"claim": claim, "p": None, "p_holm": None, "data": "-"}
        if missing:
            entry.update(verdict=NOT_RUN, test=claim.test, figures="no runs of " + ", ".join(f"`{m}`" for m in missing))
        else:
            entry.update(_test_claim(claim, by_row, claims.optimum_tolerance))
            entry["data"] = _data_after_claim(claim, [r for seeds in by_row.values() for r in seeds])
        judged.append(entry)
    for env in dict.fromkeys(c.env for c in claims.claims):
        family = [j for j in judged if j["claim"].env == env and j.get("p") is not None]
        for j, p, q in zip(family, holm_adjust([j["p"] for j in family]), holm_adjust([j["p_other"] for j in family])):
            j["p_holm"], j["p_other_holm"] = p, q
            j["verdict"] = HOLDS if p < claims.alpha else REFUTED if q < claims.alpha else NOT_SHOWN
    for j in judged:
        if "verdict" not in j:
            j["verdict"] = (
                NO_TEST if not j["testable"] else HOLDS if j["every_seed"] else REFUTED
            )  # the every-seed claims and the claims without a test
    return judged


# -- Tables and pages -----------------------------------------------------------------------------------------------


def _num(value, spec=".3f", missing="-"):
    return missing if value is None or (isinstance(value, float) and math.isnan(value)) else format(value, spec)


def _p(value) -> str:
    return "-" if value is None else f"{value:.2g}"


def _test_text(entry: dict[str, Any]) -> str:
    if entry.get("p") is None:
        return entry["test"]
    text = f"{entry['test']}: p = {_p(entry['p'])} (Holm {_p(entry['p_holm'])})"
    if entry["verdict"] == REFUTED:
        text += f"; the other way p = {_p(entry['p_other'])} (Holm {_p(entry['p_other_holm'])})"
    return text


def _source(claim: Claim) -> str:
    return "paper" if claim.source == "paper" else "this project's extension"


def claims_table(judged: list[dict[str, Any]]) -> str:
    """The claims of one env: statement (with the paper's words or a note), source, verdict, test, figures and
    whether the runs postdate the claim."""
    lines = ["| claim | source | verdict | test | figures | runs |", "|---|---|---|---|---|---|"]
    for entry in judged:
        claim = entry["claim"]
        detail = f"<br>*{claim.quote}*" if claim.quote else ""
        detail += f"<br>Note: {claim.note}" if claim.note else ""
        lines.append(
            f"| {claim.statement}{detail} | {_source(claim)} | **{entry['verdict']}** | {_test_text(entry)} | "
            f"{entry['figures']} | {entry['data']} |"
        )
    return "\n".join(lines)


def rows_table(rows: list[dict[str, Any]]) -> str:
    """A markdown table of :func:`summarise_rows` rows (the per-seed values where a row has at most 5 seeds)."""
    header = [
        "row",
        "what it runs",
        "seeds",
        "success, mean",
        "95 % bootstrap interval",
        "worst seed",
        "per seed",
        "fragile seeds",
        "seeds within 0.01 of the optimum",
        "exact optimum",
        "training episodes",
        "frames / run",
        "wall s / run",
        "commits",
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        interval = f"[{_num(r['low'])}, {_num(r['high'])}]" if r["seeds"] > 1 else "- (1 seed)"
        lines.append(
            "| "
            + " | ".join(
                [
                    f"`{r['row']}`",
                    r["what"],
                    str(r["seeds"]),
                    _num(r["mean"]) + (" (exact)" if r["exact"] else ""),
                    interval,
                    _num(r["worst"]),
                    ", ".join(_num(v) for v in r["per_seed"]) if r["seeds"] <= 5 else "(in the files)",
                    str(r["fragile"]) if r["exact"] else "-",
                    "-" if r["within_optimum"] is None else f"{r['within_optimum']} of {r['seeds']}",
                    _num(r["optimum"], ".4f", "unknown"),
                    _num(r["episodes"], ",.0f"),
                    _num(r["frames"], ",.0f"),
                    _num(r["wall_s"], ".0f"),
                    _provenance_text(r["provenance"]),
                ]
            )
            + " |"
        )
    return "\n".join(lines)


HEATMAP_ROWS = ("ql_gamma0.6", "ql_gamma1.0", "ql_lp_gamma1.0")  # the paper's Fig. 9, seed 0 (the recipe path)


def _recipe_path_rows(env: str, rows: list[dict[str, Any]]) -> tuple[list, list]:
    """The cliff's rows split into the study's (the engine's) and the recipe path's few-seed checks."""
    if env != "cliff":
        return rows, []
    return [r for r in rows if r["engine"]], [r for r in rows if not r["engine"]]


def _heatmap_runs(runs: list[dict[str, Any]]) -> list[tuple[str, dict[str, Any], str]]:
    """``(row, seed 0's run, figure name)`` of each :data:`HEATMAP_ROWS` row that has a table and a layout."""
    out = []
    for name in HEATMAP_ROWS:
        run = next(
            (r for r in runs if r["env"] == "cliff" and r["row"] == name and r["seed"] == 0 and r.get("q_table")), None
        )
        if run is not None and run.get("layout"):
            out.append((name, run, f"q_values_{run['algo']}_gamma{run['gamma']}.png"))
    return out


HOW_TO_READ = (
    "Success of a run: the exact success probability of its greedy policy where the env has an exact model (the "
    "cliff, marked *exact*), judged with the **worst-case tie-break** among actions whose Q-values lie within 1e-9 of"
    " the best (a seed whose worst and best tie-breaks differ is counted as *fragile*); elsewhere its final greedy "
    "evaluation (1000 episodes). Intervals: 95 % percentile bootstrap of the mean over seeds (10000 resamples; they "
    "never leave [0, 1]). Tests: exact, one-sided, on the per-seed figures (`torchrl_lp.evaluation.significance`). "
    "The claims, their rows, tests and directions are fixed in `torchrl_lp/study/claims.yaml`; the report judges "
    "every claim there and nothing else. The *runs* column says whether every run a claim reads started after the "
    'claim was written (from each run"s provenance), and *commits* per row which commits its seeds ran at.'
)


def _results_page(runs, judged, rows_by_env, figures_by_env) -> str:
    lines = [
        "# Results",
        "",
        "Generated by `python recipes/reproduce.py --aggregate-only` from the published runs in "
        "`runs/<env>/<row>/seed<k>.json` and the claims file (do not edit by hand). The cliff's few-seed checks of "
        f"the recipe path are on [their own page]({RECIPE_PATH_PAGE}).",
        "",
        HOW_TO_READ,
        "",
        "Verdicts: " + VERDICT_RULE,
        "",
        "## Claims and verdicts",
        "",
    ]
    for env in rows_by_env:
        env_claims = [j for j in judged if j["claim"].env == env]
        lines += [f"### {env}: claims", ""]
        lines += [claims_table(env_claims), ""] if env_claims else ["No claim names this env.", ""]
        if env in figures_by_env:
            lines += [f"![{env}: learning curves of the claims' rows]({figures_by_env[env]})", ""]
    lines += ["## Every row", ""]
    for env, rows in rows_by_env.items():
        study_rows, _ = _recipe_path_rows(env, rows)
        lines += [f"### {env}: every row", ""]
        if not study_rows:  # only the recipe path's checks: on their page
            lines += [
                f"No study row has runs yet; the recipe path's checks are on [their page]({RECIPE_PATH_PAGE}).",
                "",
            ]
            continue
        best = max(study_rows, key=lambda r: (r["mean"], r["worst"]))
        lines += [
            f"Best row by mean: `{best['row']}`, mean {_num(best['mean'])}, worst seed {_num(best['worst'])} "
            f"({best['seeds']} seeds).",
            "",
            rows_table(study_rows),
            "",
        ]
    return "\n".join(lines)


def _recipe_path_page(runs, rows_by_env) -> str:
    lines = [
        "# Results: the recipe path's checks on the cliff",
        "",
        "Generated with [Results](results.md) from the same files (do not edit by hand). These rows run through "
        "`recipes/train.py` (the TorchRL collector, transforms and losses) on a few seeds, as a check that the "
        "recipe path learns what the seed-batched engine does; the study's rows and its claims are on the results "
        "page.",
        "",
        HOW_TO_READ,
        "",
    ]
    _, recipe_rows = _recipe_path_rows("cliff", rows_by_env.get("cliff", []))
    if recipe_rows:
        lines += [rows_table(recipe_rows), ""]
        for name, _, figure in _heatmap_runs(runs):
            lines += [f"![{name} Q-values, seed 0]({figure})", ""]
    return "\n".join(lines)


def status_table(judged: list[dict[str, Any]], link: str) -> str:
    """The README's short "reproduction status" table: claim, source, env, verdict and the Holm-adjusted p-value,
    then a line linking each env's claims on the results page (where the figures and tests are)."""
    lines = ["| claim | source | env | verdict | p (Holm) |", "|---|---|---|---|---|"]
    lines += [
        f"| {j['claim'].statement} | {'paper' if j['claim'].source == 'paper' else 'extension'} | {j['claim'].env} | "
        f"**{j['verdict']}** | {_p(j.get('p_holm'))} |"
        for j in judged
    ]
    envs = dict.fromkeys(j["claim"].env for j in judged)
    lines += ["", "Figures and tests: " + ", ".join(f"[{env}]({link}#{env}-claims)" for env in envs) + "."]
    return "\n".join(lines)


def _status_text(readme: Path, judged: list[dict[str, Any]], link: str) -> str:
    text = readme.read_text()
    start, end = text.find(STATUS_START), text.find(STATUS_END)
    if start < 0 or end < start:
        raise ValueError(MARKERS_ERR.format(path=readme, start=STATUS_START, end=STATUS_END))
    return text[:start] + f"{STATUS_START}\n{status_table(judged, link)}\n" + text[end:]


def write_status(readme: str | Path, judged: list[dict[str, Any]], *, link: str = "docs/results.md") -> Path:
    """Replaces what lies between ``<!-- status:start -->`` and ``<!-- status:end -->`` in ``readme`` by
    :func:`status_table` (the markers stay; the rest of the file is untouched)."""
    readme = Path(readme)
    readme.write_text(_status_text(readme, judged, link))
    return readme


def write_report(
    runs_roots: Sequence[str | Path],
    docs: str | Path,
    *,
    readme: str | Path | None = None,
    claims: ClaimSet | None = None,
    figures: bool = True,
) -> dict[str, Any]:
    """Writes ``<docs>/results.md``, ``<docs>/results_recipe_path.md`` (and their figures, unless ``figures`` is
    False) and the status block of ``readme`` from the published runs under ``runs_roots`` and the claims file
    alone. Every claim is judged and every page composed before the first file is written.

    Returns:
        ``{"pages": {path: text}, "judged": [...]}``, the texts as written.
    """
    runs = load_runs(*runs_roots)
    claims = claims or load_claims()
    judged = judge_claims(claims, runs)
    docs = Path(docs)
    envs = [e for e in ROWS if any(r["env"] == e for r in runs)] + sorted({r["env"] for r in runs} - set(ROWS))
    rows_by_env = {env: summarise_rows(runs, env, tolerance=claims.optimum_tolerance) for env in envs}
    claim_rows = {
        env: list(dict.fromkeys(row for j in judged if j["claim"].env == env for row in j["claim"].rows))
        for env in envs
    }
    figure_names = {  # one figure per env: the learning curves of the rows its claims read, where they have runs
        env: f"results_{env}.png" for env in envs if any(r["row"] in claim_rows[env] for r in rows_by_env[env])
    }
    pages = {
        docs / RESULTS_PAGE: _results_page(runs, judged, rows_by_env, figure_names),
        docs / RECIPE_PATH_PAGE: _recipe_path_page(runs, rows_by_env),
    }
    if readme is not None:
        pages[Path(readme)] = _status_text(
            Path(readme), judged, os.path.relpath(docs / RESULTS_PAGE, Path(readme).parent)
        )
    docs.mkdir(parents=True, exist_ok=True)
    for path, text in pages.items():
        path.write_text(text)
    if figures:
        for env, name in figure_names.items():
            chosen = [r for r in rows_by_env[env] if r["row"] in claim_rows[env]]
            plot_row_bands(runs, env, chosen, docs / name)
        for name, run, figure in _heatmap_runs(runs):
            plot_value_heatmap(
                run["layout"], torch.tensor(run["q_table"]), docs / figure, show_q_values=True, title=f"{name}, seed 0"
            )
    return {"pages": {str(p): t for p, t in pages.items()}, "judged": judged}


# -- The cliff study's own README (docs/runs/cliff/README.md, SEARCH.md) --------------------------------------------


def cliff_study_page(
    runs_dir: str | Path,
    *,
    rows: Sequence[Row],
    command: str,
    figures_dir: str | Path | None = None,
    links_from: str | Path = ".",
    mdp: FiniteMDP,
    layout: str,
    p_slip: float,
) -> str:
    """The cliff engine study's page: its tables per training budget (:func:`~torchrl_lp.study.cliff.format_summary`
    of the files under ``runs_dir``) and, with ``figures_dir``, its figures (drawn there) and the hypothesis table
    (:func:`~torchrl_lp.study.figures.write_study_figures`), linked relative to ``links_from`` (the page's folder);
    ``command`` is the line the page says wrote it."""
    sections = []
    for budget in sorted({r.episodes for r in rows}):
        table = format_summary(summarise(runs_dir, [row_name(r) for r in rows if r.episodes == budget]))
        sections.append(f"## {budget} training episodes per seed (exact greedy success per seed)\n\n{table}")
        if figures_dir is not None:
            paths, hypothesis = write_study_figures(
                runs_dir, figures_dir, mdp=mdp, layout=layout, p_slip=p_slip, episodes=budget
            )
            links = "\n".join(f"![{p.stem}]({os.path.relpath(p, links_from)})" for p in paths)
            sections.append(
                f"### LP's target and the routes' loop-free success under exploration ({budget} episodes)\n\n"
                f"{hypothesis}\n\n{links}"
            )
    text = "\n\n".join(sections)
    return f"# Cliff study (torchrl_lp.tabular)\n\nWritten by `{command}`.\n\n{text}\n"

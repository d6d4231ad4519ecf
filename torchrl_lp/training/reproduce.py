"""The paper's comparisons over seeds: hydra multiruns of ``recipes/train.py`` on the joblib launcher, then one report.

:data:`COMPARISONS` lists the (algo, gamma) rows of each env (the paper's Table 1 and Fig. 6). :func:`sweep_commands`
turns an env's rows into hydra multirun command lines (one per algorithm: its gammas x the seeds, run ``jobs`` at a
time by ``hydra/launcher=joblib``); every run writes ``<out>/<env>/<algo>_gamma<gamma>/seed<seed>/results.json``.
:func:`summarise` and :func:`write_results_markdown` turn those files into tables (mean success over seeds with a 95 %
interval across seeds, the exact optimum where one is known, frames and wall time per run) and learning-curve figures
with bands over seeds.
"""

from __future__ import annotations

import json
import math
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any, Iterable

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from torchrl_lp.analysis import plot_value_heatmap  # noqa: E402
from torchrl_lp.eval import mean_interval  # noqa: E402
from torchrl_lp.training.report import algo_label, history_points  # noqa: E402

__all__ = ["COMPARISONS", "HEATMAP_ROWS", "format_markdown_table", "load_results", "plot_seed_bands", "summarise", "sweep_commands",
           "write_heatmaps", "write_results_markdown"]

COMPARISONS: dict[str, tuple[tuple[str, float], ...]] = {
    "cliff": (("ql", 0.6), ("ql", 0.9), ("ql", 1.0), ("ql_lp", 1.0), ("mc", 1.0), ("mc_lp", 1.0)),
    "doom": (("mc", 1.0), ("mc", 0.9), ("mc_lp", 1.0)),
    "grasp": (("ppo", 0.7), ("ppo", 1.0), ("ppo_lp", 1.0)),
}
# The cliff curves plot the exact greedy success, logged after every update, so its 10-episode Monte-Carlo check runs
# only every 10th update; the other envs keep their env_algo settings.
SWEEP_OVERRIDES: dict[str, tuple[str, ...]] = {"cliff": ("eval.every=10",)}
HEATMAP_ROWS = (("ql", 0.6), ("ql", 1.0), ("ql_lp", 1.0))  # the paper's Fig. 9
UNKNOWN_ENV_ERR = "No comparison for env {env!r}; choose from {choices}."
NO_RESULTS_ERR = "No results.json under {root}: run the sweeps first (recipes/reproduce.py without --aggregate-only)."


def sweep_commands(env: str, *, seeds: int, jobs: int, out_dir: str | Path, train_script: str | Path, launcher: str = "joblib",
                   overrides: Iterable[str] = ()) -> list[list[str]]:
    """The hydra multirun command lines of ``env``'s comparison, one per algorithm (its gammas x the seeds).

    ``launcher="joblib"`` runs ``jobs`` runs at a time on this machine; another hydra launcher (e.g. ``submitit_slurm``)
    gets the runs as its jobs, configured by ``overrides``.

    Examples:
        >>> cmds = sweep_commands("doom", seeds=5, jobs=2, out_dir="multirun", train_script="recipes/train.py")
        >>> [c[5:8] for c in cmds]
        [['env=doom', 'algo=mc', 'gamma=1.0,0.9'], ['env=doom', 'algo=mc_lp', 'gamma=1.0']]
        >>> cmds[0][8], cmds[0][3]
        ('seed=0,1,2,3,4', 'hydra/launcher=joblib')
    """
    if env not in COMPARISONS:
        raise ValueError(UNKNOWN_ENV_ERR.format(env=env, choices=sorted(COMPARISONS)))
    gammas_of: dict[str, list[float]] = defaultdict(list)
    for algo, gamma in COMPARISONS[env]:
        gammas_of[algo].append(gamma)
    launch = ["hydra/launcher=joblib", f"hydra.launcher.n_jobs={jobs}"] if launcher == "joblib" else [f"hydra/launcher={launcher}"]
    return [
        [sys.executable, str(train_script), "-m", *launch, f"env={env}",
         f"algo={algo}", "gamma=" + ",".join(str(g) for g in gammas), "seed=" + ",".join(str(s) for s in range(seeds)),
         "progress=false", f"hydra.sweep.dir={Path(out_dir) / env}", "hydra.sweep.subdir=${algo.name}_gamma${gamma}/seed${seed}",
         *SWEEP_OVERRIDES.get(env, ()), *overrides]
        for algo, gammas in gammas_of.items()
    ]


def load_results(root: str | Path) -> list[dict[str, Any]]:
    """Every ``results.json`` below ``root``, in path order."""
    paths = sorted(Path(root).glob("**/results.json"))
    if not paths:
        raise FileNotFoundError(NO_RESULTS_ERR.format(root=root))
    return [json.loads(p.read_text()) for p in paths]


def _runs_of(results: list[dict[str, Any]], env: str, algo: str, gamma: float) -> list[dict[str, Any]]:
    """The runs of one comparison row, by seed."""
    return sorted((r for r in results if r["env"] == env and r["algo"] == algo and r["gamma"] == gamma), key=lambda r: r["seed"])


def summarise(results: list[dict[str, Any]], env: str) -> list[dict[str, Any]]:
    """One row per (algo, gamma) of ``env``'s comparison that has runs: success over seeds and the run budget.

    Examples:
        >>> runs = [{"env": "doom", "algo": "mc", "gamma": 1.0, "seed": s, "success_rate": p, "train_frames": 10,
        ...          "train_episodes": 4, "wall_time_s": 2.0, "risky_success_fraction": None} for s, p in enumerate([0.5, 0.7])]
        >>> row = summarise(runs, "doom")[0]
        >>> row["seeds"], round(row["success_mean"], 2), [round(v, 2) for v in row["per_seed"]]
        (2, 0.6, [0.5, 0.7])
    """
    rows = []
    for algo, gamma in COMPARISONS[env]:
        runs = _runs_of(results, env, algo, gamma)
        if not runs:
            continue
        success = [r["success_rate"] for r in runs]
        low, high = mean_interval(success)  # Student t over seeds, clipped to [0, 1] below (NaN for one seed)
        risky = [r["risky_success_fraction"] for r in runs if r.get("risky_success_fraction") is not None]
        rows.append({
            "algo": algo, "gamma": gamma, "seeds": len(runs), "per_seed": success,
            "success_mean": float(np.mean(success)), "seed_ci_low": low if math.isnan(low) else max(0.0, low),
            "seed_ci_high": high if math.isnan(high) else min(1.0, high),
            "optimal_success_rate": runs[0].get("optimal_success_rate"),
            "exact_greedy_success_mean": float(np.mean([r["exact_greedy_success"] for r in runs])) if "exact_greedy_success" in runs[0] else None,
            "risky_success_fraction": float(np.mean(risky)) if risky else None,
            "train_episodes": runs[0]["train_episodes"],
            "frames_per_run": float(np.mean([r["train_frames"] for r in runs])),
            "wall_time_s_per_run": float(np.mean([r["wall_time_s"] for r in runs])),
        })
    return rows


def _fmt(value, spec=".3f", missing="-"):
    return missing if value is None or (isinstance(value, float) and math.isnan(value)) else format(value, spec)


def format_markdown_table(rows: list[dict[str, Any]]) -> str:
    """A markdown table of :func:`summarise` rows."""
    exact = any(r["exact_greedy_success_mean"] is not None for r in rows)
    header = ["run", "seeds", "success, mean", "95 % interval across seeds", "per seed", "exact optimum"]
    header += ["exact greedy success, mean"] if exact else []
    header += ["successes via the risk area", "frames / run", "wall s / run"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        cells = [algo_label(r["algo"], r["gamma"]), str(r["seeds"]), _fmt(r["success_mean"]),
                 f"[{_fmt(r['seed_ci_low'])}, {_fmt(r['seed_ci_high'])}]" if r["seeds"] > 1 else "- (1 seed)",
                 ", ".join(_fmt(v) for v in r["per_seed"]), _fmt(r["optimal_success_rate"], ".4f", "unknown")]
        cells += [_fmt(r["exact_greedy_success_mean"])] if exact else []
        cells += [_fmt(r["risky_success_fraction"], ".2f"), f"{r['frames_per_run']:,.0f}", f"{r['wall_time_s_per_run']:.0f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_seed_bands(results: list[dict[str, Any]], env: str, path: str | Path) -> Path:
    """One panel per row of ``env``'s comparison: each seed's curve (thin), their mean (thick) and min-max band.

    The curve is the exact success of the greedy policy where the env has one (the cliff), else the periodic greedy
    evaluation (``eval_success``); the dashed line is the exact optimum where known (the paper's Fig. 6).
    """
    rows = [(algo, gamma) for algo, gamma in COMPARISONS[env] if _runs_of(results, env, algo, gamma)]
    columns = min(3, len(rows))
    figure, panels = plt.subplots(math.ceil(len(rows) / columns), columns, figsize=(3.7 * columns, 2.9 * math.ceil(len(rows) / columns)),
                                  sharex=True, sharey=True, squeeze=False)
    for axes in panels.flat[len(rows):]:
        axes.set_visible(False)
    for axes, (algo, gamma) in zip(panels.flat, rows):
        runs = _runs_of(results, env, algo, gamma)
        key = "exact_success" if "exact_success" in runs[0]["history"][0] else "eval_success"
        curves = [history_points(r["history"], key) for r in runs]
        length = min(len(c) for c in curves)
        episodes = np.array([e for e, _ in curves[0][:length]])
        values = np.array([[v for _, v in c[:length]] for c in curves])
        for curve in values:
            axes.plot(episodes, curve, lw=0.6, alpha=0.5)
        axes.fill_between(episodes, values.min(0), values.max(0), color="grey", alpha=0.2, lw=0)
        axes.plot(episodes, values.mean(0), color="k", lw=1.6)
        if runs[0].get("optimal_success_rate") is not None:
            axes.axhline(runs[0]["optimal_success_rate"], color="k", ls="--", lw=0.8)
        axes.set_title(f"{algo_label(algo, gamma)} ({len(runs)} seed{'s' if len(runs) != 1 else ''})", fontsize=10)
        axes.set_ylim(-0.02, 1.05)
        axes.set_ylabel("exact greedy success" if key == "exact_success" else "greedy eval success", fontsize=9)
    for axes in panels[-1]:
        axes.set_xlabel("training episodes")
    figure.suptitle(f"{env}: per seed (thin), mean (thick), min-max band (grey)")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return Path(path)


def write_heatmaps(results: list[dict[str, Any]], out_dir: str | Path) -> list[Path]:
    """The cliff's greedy-value heatmaps of seed 0 for :data:`HEATMAP_ROWS` (the paper's Fig. 9)."""
    paths = []
    for algo, gamma in HEATMAP_ROWS:
        run = next((r for r in _runs_of(results, "cliff", algo, gamma) if r["seed"] == 0), None)
        if run is not None:
            paths.append(plot_value_heatmap(run["layout"], torch.tensor(run["q_table"]), Path(out_dir) / f"q_values_{algo}_gamma{gamma}.png",
                                            show_q_values=True, title=f"{algo_label(algo, gamma)}, seed 0"))
    return paths


def write_results_markdown(results: list[dict[str, Any]], path: str | Path, *, machine: str, durations: dict[str, float]) -> Path:
    """``path`` (e.g. ``docs/results.md``): per env a table, its seed-band figure (written next to it) and notes."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = ["# Results", "", f"Machine: {machine}.", "",
             "Success: each run's final evaluation (1000 episodes, greedy policy; `eval.exploration`). The interval is a Student-t 95 % interval of the mean over seeds, clipped to [0, 1]. "
             "Frames / run: the training transitions learnt from (one whole episode per env per iteration).", ""]
    for env in COMPARISONS:
        rows = summarise(results, env)
        if not rows:
            continue
        figure = plot_seed_bands(results, env, path.parent / f"results_{env}.png")
        took = (f" The sweep took {durations[env] / 60:.1f} min." if env in durations else
                " No sweep of this env is recorded for this report: its rows are earlier finished runs (see the seeds column).")
        lines += [f"## {env}", "", f"Success over the final evaluation of each run, {rows[0]['train_episodes']} training episodes per run.{took}",
                  "", format_markdown_table(rows), "", f"![{env} learning curves]({figure.name})", ""]
    path.write_text("\n".join(lines))
    return path

"""The cliff-walk reproduction (``make demo``): QL at several gammas, QL-LP, MC and MC-LP over seeds, against the exact
optimum, in one table and three figures (the paper's Fig. 6 left, Fig. 9 and Table 1's comparison)."""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402
from tqdm.auto import tqdm  # noqa: E402

from torchrl_lp.analysis import plot_value_heatmap  # noqa: E402
from torchrl_lp.eval import wilson_interval  # noqa: E402
from torchrl_lp.training.loop import train  # noqa: E402
from torchrl_lp.training.report import algo_label  # noqa: E402

__all__ = ["CLIFF_ROWS", "run_cliff_reproduction", "summarise", "format_table"]

# (algo, gamma) rows of the comparison; the heatmap rows are the paper's Fig. 9.
CLIFF_ROWS = (("ql", 0.6), ("ql", 0.9), ("ql", 1.0), ("ql_lp", 1.0), ("mc", 1.0), ("mc_lp", 1.0))
HEATMAP_ROWS = (("ql", 0.6), ("ql", 1.0), ("ql_lp", 1.0))


def _run_one(config_dir: str, overrides: list[str], run_dir: str) -> dict[str, Any]:
    with initialize_config_dir(config_dir=config_dir, version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    return train(cfg, run_dir)


def run_cliff_reproduction(*, config_dir: str | Path, out_dir: str | Path, seeds: int = 5, workers: int = 2, extra_overrides: tuple[str, ...] = ()) -> list[dict[str, Any]]:
    """Runs every (algo, gamma, seed) of :data:`CLIFF_ROWS` in ``workers`` processes; returns their results."""
    out_dir = Path(out_dir)
    jobs = []
    for algo, gamma in CLIFF_ROWS:
        for seed in range(seeds):
            run_dir = out_dir / f"{algo}_gamma{gamma}" / f"seed{seed}"
            run_dir.mkdir(parents=True, exist_ok=True)
            # The curves use the exact success of the greedy policy, logged after every update, so the 10-episode
            # Monte-Carlo evaluation runs only every 10th update here (the final 1000-episode one always runs).
            overrides = ["env=cliff", f"algo={algo}", f"gamma={gamma}", f"seed={seed}", "progress=false", "eval.every=10", *extra_overrides]
            jobs.append((str(Path(config_dir).resolve()), overrides, str(run_dir)))
    results = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(_run_one, *job) for job in jobs]
        for future in tqdm(futures, desc="cliff reproduction runs"):
            results.append(future.result())
    return results


def summarise(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (algo, gamma): pooled success with its Wilson interval, per-seed extremes, exact references."""
    rows = []
    for algo, gamma in CLIFF_ROWS:
        runs = [r for r in results if r["algo"] == algo and r["gamma"] == gamma]
        if not runs:
            continue
        successes = sum(round(r["success_rate"] * r["eval_episodes"]) for r in runs)
        trials = sum(r["eval_episodes"] for r in runs)
        low, high = wilson_interval(successes, trials)
        rows.append({
            "algo": algo,
            "gamma": gamma,
            "seeds": len(runs),
            "success_rate": successes / trials,
            "ci_low": low,
            "ci_high": high,
            "seed_min": min(r["success_rate"] for r in runs),
            "seed_max": max(r["success_rate"] for r in runs),
            "exact_greedy_success_mean": float(np.mean([r["exact_greedy_success"] for r in runs])),
            "optimal_success_rate": runs[0]["optimal_success_rate"],
            "discounted_optimal_success": runs[0]["discounted_optimal_success"],
            "value_plateau_max_spread": float(np.mean([r["value_plateau_max_spread"] for r in runs])),
            "risky_success_fraction": _mean_or_none([r["risky_success_fraction"] for r in runs]),
            "train_episodes": runs[0]["train_episodes"],
            "wall_time_s_mean": float(np.mean([r["wall_time_s"] for r in runs])),
        })
    return rows


def _mean_or_none(values):
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def format_table(rows: list[dict[str, Any]]) -> str:
    header = (f"{'algo':<7} {'gamma':>5} {'success [95% CI]':>22} {'seeds min-max':>14} {'exact greedy':>12} "
              f"{'optimum':>7} {'disc.-opt.':>10} {'plateau spread':>14} {'via slip':>8}")
    lines = [header, "-" * len(header)]
    for r in rows:
        risky = "-" if r["risky_success_fraction"] is None else f"{r['risky_success_fraction']:.2f}"
        lines.append(
            f"{r['algo']:<7} {r['gamma']:>5.2f} {r['success_rate']:>8.3f} [{r['ci_low']:.3f}, {r['ci_high']:.3f}] "
            f"{r['seed_min']:>6.3f}-{r['seed_max']:.3f} {r['exact_greedy_success_mean']:>12.3f} {r['optimal_success_rate']:>7.3f} "
            f"{r['discounted_optimal_success']:>10.4f} {r['value_plateau_max_spread']:>14.3f} {risky:>8}"
        )
    return "\n".join(lines)


def plot_learning_curves(results: list[dict[str, Any]], path: Path) -> Path:
    """Exact greedy success vs training episodes, one panel per row of the table: every seed (thin), their mean
    (thick) and min-max band (the paper's Fig. 6 left)."""
    figure, panels = plt.subplots(2, 3, figsize=(11, 5.5), sharex=True, sharey=True)
    for axes, (algo, gamma) in zip(panels.flat, CLIFF_ROWS):
        runs = [r for r in results if r["algo"] == algo and r["gamma"] == gamma]
        if not runs:
            continue
        episodes = np.array([row["episodes"] for row in runs[0]["history"]])
        curves = np.array([[row["exact_success"] for row in r["history"]] for r in runs])
        for curve in curves:
            axes.plot(episodes, curve, lw=0.6, alpha=0.5)
        axes.fill_between(episodes, curves.min(0), curves.max(0), color="grey", alpha=0.15, lw=0)
        axes.plot(episodes, curves.mean(0), color="k", lw=1.6, label="mean over seeds")
        axes.axhline(runs[0]["optimal_success_rate"], color="k", ls="--", lw=0.8)
        axes.set_title(algo_label(algo, gamma), fontsize=10)
        axes.set_ylim(-0.02, 1.05)
    for axes in panels[-1]:
        axes.set_xlabel("training episodes")
    for axes in panels[:, 0]:
        axes.set_ylabel("exact success of greedy policy")
    figure.suptitle(f"Slip cliff-walk: {len({r['seed'] for r in results})} seeds per panel (dashed: the optimum)")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def write_report(results: list[dict[str, Any]], out_dir: str | Path) -> tuple[str, list[Path]]:
    """Writes ``summary.json``, ``table.txt``, the learning curves and the Fig. 9 heatmaps; returns the table."""
    out_dir = Path(out_dir)
    rows = summarise(results)
    table = format_table(rows)
    (out_dir / "summary.json").write_text(json.dumps(rows, indent=2))
    (out_dir / "table.txt").write_text(table + "\n")
    figures = [plot_learning_curves(results, out_dir / "learning_curves.png")]
    for algo, gamma in HEATMAP_ROWS:
        run = next((r for r in results if r["algo"] == algo and r["gamma"] == gamma and r["seed"] == 0), None)
        if run is not None:
            figures.append(plot_value_heatmap(run["layout"], torch.tensor(run["q_table"]), out_dir / f"q_values_{algo}_gamma{gamma}.png",
                                              show_q_values=True, title=f"{algo_label(algo, gamma)}, seed 0"))
    return table, figures

"""What a run writes besides its scalars: the learning-curve figure and the comparison table (the exact analysis of a
Q-table, where the env's model is known, is the task's ``final_analysis``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["algo_label", "compare_table", "plot_learning_curve", "plot_runs"]


def history_points(history: list[dict[str, float]], key: str) -> list[tuple[int, float]]:
    """``(training episodes, value)`` of every history row that logged ``key``."""
    return [(row["episodes"], row[key]) for row in history if key in row]


def plot_learning_curve(history: list[dict[str, float]], path: Path, *, title: str, optimum: float | None = None) -> Path:
    """Evaluated success rate (and the exact greedy success where known) against training episodes."""
    figure, axes = plt.subplots(figsize=(6, 3.5))
    for key, label in (("eval_success", "evaluated (greedy)"), ("exact_success", "exact (greedy policy)"), ("train_success", "training episodes")):
        points = history_points(history, key)
        if points:
            x, y = zip(*points)
            axes.plot(x, y, label=label, lw=1.2)
    if optimum is not None:
        axes.axhline(optimum, color="k", ls="--", lw=0.8, label="optimum")
    axes.set(xlabel="training episodes", ylabel="success rate", ylim=(-0.02, 1.02), title=title)
    axes.legend(loc="lower right", fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path


def algo_label(algo: str, gamma: float) -> str:
    """The paper's way of naming a row: ``ql_lp`` at gamma 1 -> ``QL-LP gamma=1.0``."""
    return f"{algo.upper().replace('_', '-')} gamma={gamma}"


def _label(run: dict[str, Any]) -> str:
    return f"{algo_label(run['algo'], run['gamma'])} seed={run['seed']}"


def compare_table(runs: list[dict[str, Any]]) -> str:
    """One line per run: success with its Wilson interval, the route (share of successes through the risk area), budget."""
    header = f"{'run':<28} {'success [95% CI]':>22} {'episodes':>8} {'via risk area':>13} {'mean length':>11} {'train episodes':>14} {'frames':>8} {'wall s':>7}"
    lines = [header, "-" * len(header)]
    for run in runs:
        risky = "-" if run["risky_success_fraction"] is None else f"{run['risky_success_fraction']:.2f}"
        lines.append(f"{_label(run):<28} {run['success_rate']:>8.3f} [{run['ci_low']:.3f}, {run['ci_high']:.3f}] {run['eval_episodes']:>8} "
                     f"{risky:>13} {run['mean_episode_length']:>11.1f} {run['train_episodes']:>14} {run['train_frames']:>8} {run['wall_time_s']:>7.0f}")
    return "\n".join(lines)


def plot_runs(runs: list[dict[str, Any]], path: Path, *, key: str = "eval_success", title: str = "") -> Path:
    """The ``key`` learning curve (e.g. the periodic greedy evaluation) of several runs against training episodes."""
    figure, axes = plt.subplots(figsize=(7, 4))
    for run in runs:
        points = history_points(run["history"], key)
        if points:
            x, y = zip(*points)
            axes.plot(x, y, lw=1.3, marker=".", label=f"{_label(run)}: final {run['success_rate']:.3f}")
    axes.set(xlabel="training episodes", ylabel=key.replace("_", " "), ylim=(-0.02, 1.02), title=title)
    axes.legend(fontsize=8, loc="lower right")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path

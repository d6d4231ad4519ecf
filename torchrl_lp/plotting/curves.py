"""Learning curves of training runs: one run's success against training episodes (what every run writes as
``learning_curve.png``) and several runs' curves side by side (``recipes/compare.py``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from torchrl_lp.evaluation.compare import run_label  # noqa: E402

__all__ = ["history_points", "plot_learning_curve", "plot_runs"]


def history_points(history: list[dict[str, float]], key: str) -> list[tuple[int, float]]:
    """``(training episodes, value)`` of every history row that logged ``key``.

    Examples:
        >>> history_points(
        ...     [{"episodes": 8, "loss": 0.5}, {"episodes": 16, "loss": 0.2, "eval_success": 0.4}], "eval_success"
        ... )
        [(16, 0.4)]
    """
    return [(row["episodes"], row[key]) for row in history if key in row]


def plot_learning_curve(
    history: list[dict[str, float]], path: Path, *, title: str, optimum: float | None = None
) -> Path:
    """Evaluated success rate (and the exact greedy success where known) against training episodes."""
    figure, axes = plt.subplots(figsize=(6, 3.5))
    for key, label in (
        ("eval_success", "evaluated (greedy)"),
        ("exact_success", "exact (greedy policy)"),
        ("train_success", "training episodes"),
    ):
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


def plot_runs(runs: list[dict[str, Any]], path: Path, *, key: str = "eval_success", title: str = "") -> Path:
    """The ``key`` learning curve (e.g. the periodic greedy evaluation) of several runs against training episodes."""
    figure, axes = plt.subplots(figsize=(7, 4))
    for run in runs:
        points = history_points(run["history"], key)
        if points:
            x, y = zip(*points)
            axes.plot(x, y, lw=1.3, marker=".", label=f"{run_label(run)}: final {run['success_rate']:.3f}")
    axes.set(xlabel="training episodes", ylabel=key.replace("_", " "), ylim=(-0.02, 1.02), title=title)
    axes.legend(fontsize=8, loc="lower right")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path

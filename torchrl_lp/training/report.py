"""What a run writes besides its scalars: the learning-curve figure and, on the cliff, the exact analysis of its Q-table."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from torchrl_lp.analysis import (  # noqa: E402
    discounted_optimal_policy,
    evaluate_policy,
    greedy_loop_cells,
    greedy_policy,
    plot_value_heatmap,
    value_plateaus,
)
from torchrl_lp.envs.cliff_layout import parse_layout  # noqa: E402

__all__ = ["algo_label", "cliff_references", "cliff_analysis", "compare_table", "plot_learning_curve", "plot_runs"]


def cliff_references(task, gamma: float) -> dict[str, Any]:
    """The exact yardsticks of a cliff run: the optimum and the success of the policy optimal for the gamma-discounted
    binary return."""
    discounted = discounted_optimal_policy(task.layout, p_slip=task.p_slip, gamma=gamma)
    return {
        "layout": task.layout,
        "optimal_success_rate": task.optimal_success_rate,
        "discounted_optimal_success": float(evaluate_policy(task.layout, discounted.policy, p_slip=task.p_slip, max_steps=task.max_steps).success_rate),
    }


def table_greedy_policy(task, q_table: torch.Tensor) -> torch.Tensor:
    """The greedy policy of a cliff Q-table: ``[n_cells]`` actions, or ``[max_steps, n_cells]`` for a time-indexed
    table (rows ``cell * (max_steps + 1) + steps left``, :class:`~torchrl_lp.transforms.TimeIndexedState`)."""
    n_cells = parse_layout(task.layout).n_cells
    if q_table.shape[0] == n_cells:
        return greedy_policy(q_table)
    by_steps_left = q_table.reshape(n_cells, task.max_steps + 1, -1)
    steps_left = torch.arange(task.max_steps, 0, -1)  # at time t, max_steps - t steps are left
    return greedy_policy(by_steps_left[:, steps_left].transpose(0, 1).reshape(-1, q_table.shape[1])).reshape(task.max_steps, n_cells)


def cliff_analysis(task, q_table: torch.Tensor, *, exact_only: bool = False, plot_path: Path | None = None) -> dict[str, Any]:
    """Exact success of the greedy policy of ``q_table`` and, unless ``exact_only``, its uniformity measures (of a
    time-blind table; a time-indexed one gets its exact success and the table only)."""
    policy = table_greedy_policy(task, q_table)
    exact = evaluate_policy(task.layout, policy, p_slip=task.p_slip, max_steps=task.max_steps).success_rate
    out: dict[str, Any] = {"exact_greedy_success": float(exact)}
    if exact_only:
        return out
    if policy.ndim == 2:
        return {**out, "q_table": q_table.tolist()}
    plateaus = value_plateaus(task.layout, q_table)
    out["value_plateau_max_spread"] = plateaus.max_spread
    out["greedy_loop_cells"] = greedy_loop_cells(task.layout, q_table, p_slip=task.p_slip).tolist()
    out["q_table"] = q_table.tolist()
    if plot_path is not None:
        plot_value_heatmap(task.layout, q_table, plot_path, show_q_values=True, title=plot_path.parent.name)
    return out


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

"""The comparison table of training runs (``recipes/compare.py``): one line per run's ``results.json``."""

from __future__ import annotations

from typing import Any

__all__ = ["algo_label", "compare_table", "run_label"]


def algo_label(algo: str, gamma: float) -> str:
    """The paper's way of naming a row: ``ql_lp`` at gamma 1 -> ``QL-LP gamma=1.0``.

    Examples:
        >>> algo_label("ql_lp", 1.0)
        'QL-LP gamma=1.0'
    """
    return f"{algo.upper().replace('_', '-')} gamma={gamma}"


def run_label(run: dict[str, Any]) -> str:
    """A run's label in tables and legends: its algorithm, gamma and seed."""
    return f"{algo_label(run['algo'], run['gamma'])} seed={run['seed']}"


def compare_table(runs: list[dict[str, Any]]) -> str:
    """One line per run: success with its Wilson interval, the route (share of successes through the risk area),
    budget."""
    header = (
        f"{'run':<28} {'success [95% CI]':>22} {'episodes':>8} {'via risk area':>13} {'mean length':>11} "
        f"{'train episodes':>14} {'frames':>8} {'wall s':>7}"
    )
    lines = [header, "-" * len(header)]
    for run in runs:
        risky = "-" if run["risky_success_fraction"] is None else f"{run['risky_success_fraction']:.2f}"
        lines.append(
            f"{run_label(run):<28} {run['success_rate']:>8.3f} [{run['ci_low']:.3f}, {run['ci_high']:.3f}] "
            f"{run['eval_episodes']:>8} {risky:>13} {run['mean_episode_length']:>11.1f} {run['train_episodes']:>14} "
            f"{run['train_frames']:>8} {run['wall_time_s']:>7.0f}"
        )
    return "\n".join(lines)

"""The exact figures a training run reports for a finite task: its yardsticks and the analysis of a learned Q-table."""

from __future__ import annotations

from typing import Any

import torch

from torchrl_lp.analysis.oracle import (
    TieRobustSuccess,
    discounted_greedy_success,
    evaluate_policy,
    greedy_table_policy,
    optimal_success_rate,
    tie_robust_success,
)
from torchrl_lp.analysis.uniformity import greedy_loop_cells, value_plateaus
from torchrl_lp.mdp.finite_mdp import ModelLike, as_finite_mdp

__all__ = ["exact_references", "q_table_summary", "tie_robust_figures"]


def exact_references(
    model: ModelLike, *, gamma: float, p_slip: float | None = None, max_steps: int | None = None
) -> dict[str, float]:
    """The yardsticks of a run: the optimal success rate and that of the policy optimal for the ``gamma``-discounted
    binary return (what a converged learner at this ``gamma`` achieves).

    Args:
        model: a :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`, or a cliff layout.

    Keyword Args:
        gamma: the run's discount in (0, 1].
        p_slip: the cliff's slip probability in [0, 1] (layouts only).
        max_steps: the cliff's step limit, >= 1 (layouts only).

    Examples:
        >>> from torchrl_lp.analysis import exact_references
        >>> from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT
        >>> {k: round(v, 4) for k, v in exact_references(DEFAULT_LAYOUT, gamma=0.9, p_slip=0.1, max_steps=30).items()}
        {'optimal_success_rate': 1.0, 'discounted_optimal_success': 0.9373}
    """
    mdp = as_finite_mdp(model, p_slip=p_slip, max_steps=max_steps)
    return {
        "optimal_success_rate": optimal_success_rate(mdp).success_rate,
        "discounted_optimal_success": float(discounted_greedy_success(mdp, gamma=gamma)),
    }


def q_table_summary(
    model: ModelLike, q_table: torch.Tensor, *, p_slip: float | None = None, max_steps: int | None = None
) -> dict[str, Any]:
    """The exact success of a learned Q-table's greedy policy (lowest index among ties, what the sampled evaluation
    acts by), the same under every way of breaking ties within the default tolerance (:func:`tie_robust_figures`), its
    uniformity measures (the largest value spread over
    the deterministic regions, the states where the greedy policy loops) and the table itself. A time-indexed table
    (see :func:`~torchrl_lp.analysis.oracle.greedy_table_policy`) gets its exact success and the table only.

    Args:
        model: a :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`, or a cliff layout (whose uniformity measures keep
            the cliff's cell types: free cells, walls).
        q_table: ``[n_states, n_actions]`` or ``[n_states * (max_steps + 1), n_actions]``.

    Keyword Args:
        p_slip: the cliff's slip probability in [0, 1] (layouts only).
        max_steps: the cliff's step limit, >= 1 (layouts only).

    Examples:
        >>> import torch
        >>> from torchrl_lp.analysis import q_table_summary
        >>> summary = q_table_summary("S.G", torch.zeros(3, 4), p_slip=0.0, max_steps=5)  # greedy: always up
        >>> summary["exact_greedy_success"], summary["greedy_loop_cells"], summary["value_plateau_max_spread"]
        (0.0, [0, 1], 0.0)
    """
    mdp = as_finite_mdp(model, p_slip=p_slip, max_steps=max_steps)
    policy = greedy_table_policy(mdp, q_table)
    summary: dict[str, Any] = {
        "exact_greedy_success": float(evaluate_policy(mdp, policy).success_rate),
        **tie_robust_figures(tie_robust_success(mdp, q_table)),
    }
    if policy.ndim == 1:
        summary["value_plateau_max_spread"] = value_plateaus(model, q_table, p_slip=p_slip).max_spread
        summary["greedy_loop_cells"] = greedy_loop_cells(model, q_table, p_slip=p_slip).tolist()
    summary["q_table"] = q_table.tolist()
    return summary


def tie_robust_figures(judged: TieRobustSuccess, index: int | tuple[int, ...] = ()) -> dict[str, float]:
    """The keys a run's file gets from :func:`~torchrl_lp.analysis.oracle.tie_robust_success`, for one table (the
    batch entry ``index``): ``exact_greedy_success_worst``, ``_best``, ``_uniform`` and ``tie_tolerance``.

    Examples:
        >>> import torch
        >>> from torchrl_lp.analysis import tie_robust_figures, tie_robust_success
        >>> figures = tie_robust_figures(tie_robust_success("S.G", torch.zeros(3, 4), p_slip=0.0, max_steps=5))
        >>> figures["exact_greedy_success_worst"], figures["exact_greedy_success_best"], figures["tie_tolerance"]
        (0.0, 1.0, 1e-09)
    """
    return {
        "exact_greedy_success_worst": float(judged.worst[index]),
        "exact_greedy_success_best": float(judged.best[index]),
        "exact_greedy_success_uniform": float(judged.uniform[index]),
        "tie_tolerance": judged.tolerance,
    }

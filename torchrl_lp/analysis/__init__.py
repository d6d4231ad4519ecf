"""Exact analysis of the slip cliff-walk: success oracles, uniformity (Theorem 2) tools and figures.

- :mod:`~torchrl_lp.analysis.oracle`: :func:`optimal_success_rate` (finite-horizon DP), :func:`evaluate_policy` (any
  tabular policy, exact), :func:`discounted_optimal_policy` (value iteration on the discounted binary return),
  :func:`greedy_policy`, :func:`epsilon_greedy_policy`.
- :mod:`~torchrl_lp.analysis.uniformity`: :func:`policy_transition_matrix`, :func:`communicating_classes`,
  :func:`closed_classes`, :func:`looping_classes`, :func:`bellman_nullspace`, :func:`greedy_loop_cells`,
  :func:`value_plateaus`.
- :mod:`~torchrl_lp.analysis.plots`: :func:`plot_value_heatmap`, :func:`plot_trajectories`.

Every function that takes a learned model takes its Q-table as a ``[n_cells, 4]`` tensor indexed by the env's
``observation`` (the row-major cell index).
"""

from torchrl_lp.analysis.finite_mdp import FiniteMDP
from torchrl_lp.analysis.oracle import (
    DiscountedSolution,
    OptimalSuccess,
    PolicyEvaluation,
    discounted_optimal_policy,
    epsilon_greedy_policy,
    evaluate_policy,
    greedy_policy,
    optimal_success_rate,
    policy_distribution,
)
from torchrl_lp.analysis.plots import plot_trajectories, plot_value_heatmap
from torchrl_lp.analysis.uniformity import (
    ValuePlateaus,
    bellman_nullspace,
    closed_classes,
    communicating_classes,
    greedy_loop_cells,
    looping_classes,
    policy_transition_matrix,
    value_plateaus,
)

__all__ = [
    "DiscountedSolution",
    "FiniteMDP",
    "OptimalSuccess",
    "PolicyEvaluation",
    "ValuePlateaus",
    "bellman_nullspace",
    "closed_classes",
    "communicating_classes",
    "discounted_optimal_policy",
    "epsilon_greedy_policy",
    "evaluate_policy",
    "greedy_loop_cells",
    "greedy_policy",
    "looping_classes",
    "optimal_success_rate",
    "plot_trajectories",
    "plot_value_heatmap",
    "policy_distribution",
    "policy_transition_matrix",
    "value_plateaus",
]

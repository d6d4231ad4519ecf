"""Exact analysis of finite MDPs with a success objective (the slip cliff-walk, gymnasium's toy-text envs, your own
table): success oracles and uniformity (Theorem 2) tools, over the models of :mod:`torchrl_lp.mdp`
(:class:`FiniteMDP`, :func:`as_finite_mdp`, re-exported here).

- :mod:`~torchrl_lp.analysis.oracle`: :func:`optimal_success_rate` (finite-horizon DP), :func:`evaluate_policy` (any
  tabular or callable policy, exact), :func:`evaluate_policies` (many deterministic policies at once),
  :func:`greedy_success` (a Q-table's greedy policy, lowest index among ties), :func:`tie_robust_success` (the same
  under every way of breaking ties: worst, best, uniform), :func:`discounted_optimal_policy` (value iteration on the
  discounted binary return), :func:`discounted_greedy_success`, :func:`greedy_policy`, :func:`epsilon_greedy_policy`.
- :mod:`~torchrl_lp.analysis.uniformity`: :func:`policy_transition_matrix`, :func:`communicating_classes`,
  :func:`closed_classes`, :func:`looping_classes`, :func:`bellman_nullspace`, :func:`greedy_loop_cells`,
  :func:`value_plateaus`.
- :mod:`~torchrl_lp.analysis.summary`: :func:`exact_references`, :func:`q_table_summary`, :func:`tie_robust_figures`
  (what a run reports).

Every function takes a :class:`FiniteMDP`, or a cliff layout with its ``p_slip`` (and ``max_steps``) for the model of
:meth:`FiniteMDP.from_cliff`. A learned model is passed as its Q-table, a ``[n_states, n_actions]`` tensor indexed by
the env's ``observation`` (on the cliff: ``[n_cells, 4]``, the row-major cell index).
"""

from torchrl_lp.analysis.oracle import (
    DiscountedSolution,
    OptimalSuccess,
    PolicyEvaluation,
    TieRobustSuccess,
    discounted_greedy_success,
    discounted_optimal_policy,
    epsilon_greedy_policy,
    evaluate_policies,
    evaluate_policy,
    greedy_policy,
    greedy_success,
    greedy_table_policy,
    optimal_success_rate,
    policy_distribution,
    tie_robust_success,
)
from torchrl_lp.analysis.summary import exact_references, q_table_summary, tie_robust_figures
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
from torchrl_lp.mdp import FiniteMDP, as_finite_mdp

__all__ = [
    "DiscountedSolution",
    "FiniteMDP",
    "OptimalSuccess",
    "PolicyEvaluation",
    "TieRobustSuccess",
    "ValuePlateaus",
    "as_finite_mdp",
    "bellman_nullspace",
    "closed_classes",
    "communicating_classes",
    "discounted_greedy_success",
    "discounted_optimal_policy",
    "epsilon_greedy_policy",
    "exact_references",
    "evaluate_policies",
    "evaluate_policy",
    "greedy_loop_cells",
    "greedy_policy",
    "greedy_success",
    "greedy_table_policy",
    "looping_classes",
    "optimal_success_rate",
    "policy_distribution",
    "policy_transition_matrix",
    "q_table_summary",
    "tie_robust_figures",
    "tie_robust_success",
    "value_plateaus",
]

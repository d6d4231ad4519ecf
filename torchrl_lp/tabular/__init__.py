"""Seed-batched exact tabular learners over any :class:`~torchrl_lp.mdp.finite_mdp.FiniteMDP`.

- :mod:`~torchrl_lp.tabular.engine`: :class:`TabularConfig` (QL / MC, Loop Penalty and its variants, ``sequential`` /
  ``episode_mean`` updates, time-aware tables, living and count penalties), :func:`train_seeds` (one row) and
  :func:`train_slots` (several rows in one batch), :func:`evaluate_sampled`, :func:`exact_greedy_success` (lowest
  index among ties), :func:`tie_robust_greedy_success` (under every way of breaking ties), :func:`time_indexed_tables`.
- :mod:`~torchrl_lp.tabular.streams`: counter-based random numbers, so a seed runs the same alone or in a batch.
"""

from torchrl_lp.tabular.engine import (
    EpisodeBatch,
    SampledEvaluation,
    TabularConfig,
    TrainResult,
    evaluate_sampled,
    exact_greedy_success,
    greedy_tables,
    loop_masks,
    sample_episodes,
    shaped_rewards,
    tables_by_step,
    tie_robust_greedy_success,
    time_indexed_tables,
    train_seeds,
    train_slots,
    update_tables,
)
from torchrl_lp.tabular.streams import mix64, uniforms

__all__ = [
    "EpisodeBatch",
    "SampledEvaluation",
    "TabularConfig",
    "TrainResult",
    "evaluate_sampled",
    "exact_greedy_success",
    "greedy_tables",
    "loop_masks",
    "mix64",
    "sample_episodes",
    "shaped_rewards",
    "tables_by_step",
    "tie_robust_greedy_success",
    "time_indexed_tables",
    "train_seeds",
    "train_slots",
    "uniforms",
    "update_tables",
]

"""Success-rate evaluation: exactly N complete episodes of a policy (:func:`evaluate_success`), the confidence intervals
of a run and of a mean over seeds (:mod:`~torchrl_lp.evaluation.intervals`), and the comparison table of runs
(:mod:`~torchrl_lp.evaluation.compare`). A saved run's checkpoint is evaluated again by
:func:`torchrl_lp.training.evaluate_checkpoint.evaluate_run` (it rebuilds the run's learner)."""

from torchrl_lp.evaluation.intervals import mean_interval, student_t_quantile, wilson_interval
from torchrl_lp.evaluation.success import SuccessEvaluation, evaluate_success

__all__ = ["SuccessEvaluation", "evaluate_success", "mean_interval", "student_t_quantile", "wilson_interval"]

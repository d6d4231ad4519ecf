"""Success-rate evaluation: exactly N complete episodes of a policy (:func:`evaluate_success`), the confidence intervals
of a run and of a mean over seeds (:mod:`~torchrl_lp.evaluation.intervals`), exact tests of per-seed results
(:mod:`~torchrl_lp.evaluation.significance`), and the comparison table of runs
(:mod:`~torchrl_lp.evaluation.compare`). A saved run's checkpoint is evaluated again by
:func:`torchrl_lp.training.evaluate_checkpoint.evaluate_run` (it rebuilds the run's learner)."""

from torchrl_lp.evaluation.intervals import BOOTSTRAP_RESAMPLES, bootstrap_band, bootstrap_interval, wilson_interval
from torchrl_lp.evaluation.significance import fisher_exact_test, holm_adjust, permutation_test
from torchrl_lp.evaluation.success import SuccessEvaluation, evaluate_success

__all__ = [
    "BOOTSTRAP_RESAMPLES",
    "SuccessEvaluation",
    "bootstrap_band",
    "bootstrap_interval",
    "evaluate_success",
    "fisher_exact_test",
    "holm_adjust",
    "permutation_test",
    "wilson_interval",
]

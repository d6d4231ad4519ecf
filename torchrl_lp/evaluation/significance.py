"""Tests that fit per-seed success rates: bounded, often bimodal (a seed learns the safe route or it does not), few
seeds. No normal approximation anywhere; every p-value is exact.

- :func:`permutation_test`: the one-sided exact permutation test of a difference in mean over seeds, by enumerating
  every relabelling of the pooled seeds (counted by dynamic programming over the group sums, not sampled).
- :func:`fisher_exact_test`: the one-sided Fisher exact test of "seeds that reached X" counts (the permutation test of
  0/1 values, in closed form).
- :func:`holm_adjust`: Holm's step-down correction over a family of p-values (the claims of one env).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from torchrl_lp.evaluation.intervals import valid_counts

__all__ = ["ALTERNATIVES", "fisher_exact_test", "holm_adjust", "permutation_test"]

ALTERNATIVES = ("greater", "less")

ALTERNATIVE_ERR = "alternative must be one of {choices}, got {alternative!r}."
SAMPLES_ERR = "{name} needs at least one finite value, got {values!r}."
RESOLUTION_ERR = "resolution must be a positive finite number, got {resolution!r}."
TABLE_SIZE_ERR = (
    "The exact permutation distribution of {n_small} of {n_total} seeds at resolution {resolution} needs a table of "
    "{cells:,} cells (at most {limit:,}): pass a coarser resolution."
)
COUNTS_ERR = "fisher_exact_test needs integers 0 <= successes <= trials, trials >= 1, got {name}={successes}/{trials}."
P_VALUES_ERR = "holm_adjust needs p-values in [0, 1], got {p_values!r}."

TABLE_CELL_LIMIT = 50_000_000  # about 400 MB of float64 counts: 200 seeds a side at resolution 1e-3 fit


def _check_alternative(alternative: str) -> None:
    if alternative not in ALTERNATIVES:
        raise ValueError(ALTERNATIVE_ERR.format(choices=ALTERNATIVES, alternative=alternative))


def _finite(name: str, values: Sequence[float]) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64).reshape(-1)
    if array.size == 0 or not np.isfinite(array).all():
        raise ValueError(SAMPLES_ERR.format(name=name, values=values))
    return array


def permutation_test(
    treated: Sequence[float], control: Sequence[float], *, alternative: str = "greater", resolution: float = 1e-3
) -> float:
    """The exact one-sided p-value of "``treated``'s mean is greater (or less) than ``control``'s" under the null
    that the labels are exchangeable: the fraction of the ``C(n_t + n_c, n_t)`` ways to relabel the pooled values
    whose treated mean is at least (at most) the observed one, observed included.

    The statistic is the treated group's sum of the values rounded to ``resolution`` (an exact test of that
    statistic: per-seed differences in success below 0.001 count as ties, not as wins). All relabellings are
    counted, by a dynamic programme over (group size, group sum), so 20 seeds against 20 (1.4e11 relabellings) take
    milliseconds.

    Args:
        treated: one value per seed of the row the claim is about.
        control: one value per seed of the row it is compared with.

    Keyword Args:
        alternative: ``"greater"`` (treated higher) or ``"less"``.
        resolution: the grid the values are rounded to before summing.

    Returns:
        The p-value in (0, 1] (the observed labelling always counts).

    Raises:
        ValueError: an empty group or a non-finite value, a bad ``alternative`` or ``resolution``, or a table too
            large for the resolution (:data:`TABLE_SIZE_ERR`).

    Examples:
        >>> permutation_test([1.0, 1.0, 1.0], [0.0, 0.0, 0.0])  # 1 of the C(6, 3) = 20 labellings is as extreme
        0.05
        >>> permutation_test([0.5, 0.5], [0.5, 0.5])  # nothing to tell apart: every labelling ties
        1.0
    """
    _check_alternative(alternative)
    if isinstance(resolution, bool) or not isinstance(resolution, (int, float)) or not 0 < resolution < math.inf:
        raise ValueError(RESOLUTION_ERR.format(resolution=resolution))
    treated_values, control_values = _finite("treated", treated), _finite("control", control)
    if alternative == "less":  # "treated lower" is "control higher"
        treated_values, control_values = control_values, treated_values
    pooled = np.rint(np.concatenate([treated_values, control_values]) / resolution).astype(np.int64)
    pooled -= pooled.min()
    n_treated, n_total = len(treated_values), len(pooled)
    observed = int(pooled[:n_treated].sum())
    # The smaller group's sum decides the statistic (the other's is the total minus it): count over the smaller one.
    small = min(n_treated, n_total - n_treated)
    width = small * int(pooled.max()) + 1
    if (small + 1) * width > TABLE_CELL_LIMIT:
        raise ValueError(
            TABLE_SIZE_ERR.format(
                n_small=small, n_total=n_total, resolution=resolution, cells=(small + 1) * width, limit=TABLE_CELL_LIMIT
            )
        )
    counts = np.zeros((small + 1, width), dtype=np.float64)  # counts[k, s]: subsets of k values summing to s
    counts[0, 0] = 1.0
    for value in pooled:
        for k in range(small, 0, -1):  # largest first: each value joins a subset at most once
            counts[k, value:] += counts[k - 1, : width - value]
    sums = counts[small]
    if small == n_treated:
        extreme = sums[observed:].sum()
    else:  # the smaller group is the control: treated sum >= observed <=> control sum <= total - observed
        extreme = sums[: int(pooled.sum()) - observed + 1].sum()
    return float(min(1.0, extreme / math.comb(n_total, small)))


def _check_counts(name: str, successes: int, trials: int) -> None:
    if not valid_counts(successes, trials):
        raise ValueError(COUNTS_ERR.format(name=name, successes=successes, trials=trials))


def fisher_exact_test(
    treated_successes: int, treated_trials: int, control_successes: int, control_trials: int, *, alternative="greater"
) -> float:
    """The exact one-sided p-value of "the treated row's rate is greater (or less)" in a 2x2 table of counts (e.g.
    seeds within 0.01 of the optimum): the hypergeometric tail at the observed count, in exact integer arithmetic.

    Args:
        treated_successes: seeds of the treated row that reached it, of ``treated_trials``.
        treated_trials: the treated row's seeds.
        control_successes: likewise for the control row.
        control_trials: the control row's seeds.

    Keyword Args:
        alternative: ``"greater"`` or ``"less"``.

    Examples:
        >>> round(fisher_exact_test(20, 20, 8, 20), 7)  # 20 of 20 seeds reach the optimum against 8 of 20
        2.25e-05
        >>> fisher_exact_test(3, 3, 3, 3)
        1.0
    """
    _check_alternative(alternative)
    _check_counts("treated", treated_successes, treated_trials)
    _check_counts("control", control_successes, control_trials)
    total, reached = treated_trials + control_trials, treated_successes + control_successes

    def table(k: int) -> int:  # labellings that give the treated row k of the `reached`
        return math.comb(reached, k) * math.comb(total - reached, treated_trials - k)

    low, high = max(0, treated_trials - (total - reached)), min(reached, treated_trials)
    tail = range(treated_successes, high + 1) if alternative == "greater" else range(low, treated_successes + 1)
    return float(math.fsum(table(k) for k in tail) / math.comb(total, treated_trials))


def holm_adjust(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the input order: rejecting every hypothesis whose adjusted p-value is
    below ``alpha`` controls the family-wise error rate at ``alpha``.

    Examples:
        >>> holm_adjust([0.01, 0.04, 0.03])
        [0.03, 0.06, 0.06]
    """
    values = [float(p) for p in p_values]
    if any(not 0.0 <= p <= 1.0 for p in values):
        raise ValueError(P_VALUES_ERR.format(p_values=p_values))
    order = sorted(range(len(values)), key=values.__getitem__)
    adjusted, running = [0.0] * len(values), 0.0
    for rank, index in enumerate(order):
        running = max(running, min(1.0, (len(values) - rank) * values[index]))
        adjusted[index] = running
    return adjusted

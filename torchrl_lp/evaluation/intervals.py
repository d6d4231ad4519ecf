"""Confidence intervals for success rates: the Wilson score interval of one run's episodes and the percentile bootstrap
interval of a mean over seeds (both stay inside [0, 1]; no SciPy needed)."""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np

__all__ = ["BOOTSTRAP_RESAMPLES", "bootstrap_band", "bootstrap_interval", "valid_counts", "wilson_interval"]

BOOTSTRAP_RESAMPLES = 10_000

WILSON_ARGS_ERR = "wilson_interval needs integers 0 <= successes <= trials and trials >= 1, got {successes}/{trials}."
CONFIDENCE_ERR = "confidence must lie in (0, 1), got {confidence}."
RESAMPLES_ERR = "resamples must be a positive integer, got {resamples!r}."
VALUES_ERR = "A bootstrap interval needs finite values, got {values}."
CURVES_ERR = "bootstrap_band needs curves of shape [n_seeds >= 2, n_points], got {shape}."


def _percentile_bootstrap(values: np.ndarray, confidence: float, resamples: int, seed: int) -> np.ndarray:
    """``[2, *points]``: the central ``confidence`` range of the means over axis 0 of resamples of ``values``'s rows
    (the seeds), clamped to the values' range (a resampled mean lies in it up to a rounding)."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(CONFIDENCE_ERR.format(confidence=confidence))
    if isinstance(resamples, bool) or not isinstance(resamples, int) or resamples < 1:
        raise ValueError(RESAMPLES_ERR.format(resamples=resamples))
    if not np.isfinite(values).all():
        raise ValueError(VALUES_ERR.format(values=values.tolist()))
    picks = np.random.default_rng(seed).integers(0, len(values), size=(resamples, len(values)))
    tail = (1.0 - confidence) / 2
    bounds = np.quantile(values[picks].mean(axis=1), [tail, 1.0 - tail], axis=0, method="inverted_cdf")
    bounds = np.clip(bounds, values.min(axis=0), values.max(axis=0))
    constant = values.min(axis=0) == values.max(axis=0)  # every resample is that value (its float mean may not be)
    return np.where(constant, values[0], bounds)


def bootstrap_interval(
    values, *, confidence: float = 0.95, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0
) -> tuple[float, float]:
    """The percentile bootstrap interval of the mean of ``values`` (e.g. one success rate per seed): the central
    ``confidence`` range of the means of ``resamples`` resamples of the seeds, drawn with replacement by a generator
    seeded with ``seed`` (the same values always give the same interval).

    A mean of resampled values never leaves the values' range, so an interval of success rates never leaves [0, 1]
    (unlike a Student-t interval on bounded, bimodal per-seed values). NaNs for fewer than two values.

    Examples:
        >>> low, high = bootstrap_interval([0.0, 1.0, 1.0, 1.0, 1.0])
        >>> 0.0 <= low < 0.8 < high == 1.0
        True
        >>> bootstrap_interval([0.7, 0.7, 0.7])
        (0.7, 0.7)
    """
    values = np.asarray([float(v) for v in values], dtype=np.float64)
    if len(values) < 2:
        return math.nan, math.nan
    low, high = _percentile_bootstrap(values, confidence, resamples, seed)
    return float(low), float(high)


def bootstrap_band(
    curves, *, confidence: float = 0.95, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`bootstrap_interval` at every point of ``curves``, float ``[n_seeds, n_points]`` (one learning curve
    per seed, resampled whole): the ``(low, high)`` band of the mean curve, each ``[n_points]``.

    Examples:
        >>> low, high = bootstrap_band([[0.0, 1.0], [1.0, 1.0]])
        >>> low.tolist(), high.tolist()
        ([0.0, 1.0], [1.0, 1.0])
    """
    curves = np.asarray(curves, dtype=np.float64)
    if curves.ndim != 2 or len(curves) < 2:
        raise ValueError(CURVES_ERR.format(shape=curves.shape))
    low, high = _percentile_bootstrap(curves, confidence, resamples, seed)
    return low, high


def valid_counts(successes, trials) -> bool:
    """``successes`` of ``trials`` are integers (not bools), ``0 <= successes <= trials`` and ``trials >= 1``."""
    return (
        not isinstance(successes, bool)
        and not isinstance(trials, bool)
        and int(successes) == successes
        and int(trials) == trials
        and 0 <= successes <= trials
        and trials >= 1
    )


def wilson_interval(successes: int, trials: int, *, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion.

    Args:
        successes: number of successes, ``0 <= successes <= trials``.
        trials: number of trials, at least 1.

    Keyword Args:
        confidence (float): two-sided confidence level in (0, 1). Defaults to 0.95 (z = 1.95996...).

    Returns:
        ``(low, high)``, within [0, 1].

    Examples:
        >>> low, high = wilson_interval(8, 10)
        >>> round(low, 4), round(high, 4)
        (0.4902, 0.9433)
    """
    if not valid_counts(successes, trials):
        raise ValueError(WILSON_ARGS_ERR.format(successes=successes, trials=trials))
    if not 0.0 < confidence < 1.0:
        raise ValueError(CONFIDENCE_ERR.format(confidence=confidence))
    z = NormalDist().inv_cdf(0.5 + confidence / 2)
    n, p = float(trials), successes / trials
    denominator = 1 + z * z / n
    center = (p + z * z / (2 * n)) / denominator
    half_width = z / denominator * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    # Mathematically low <= p <= high; the clamps only remove rounding (e.g. a 1e-17 lower bound at 0 successes).
    return max(0.0, min(p, center - half_width)), min(1.0, max(p, center + half_width))

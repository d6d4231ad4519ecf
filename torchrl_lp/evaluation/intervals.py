"""Confidence intervals for success rates: the Wilson score interval of one run's episodes and the Student-t interval
of a mean over seeds (no SciPy needed)."""

from __future__ import annotations

import math
from functools import lru_cache
from statistics import NormalDist

import torch

__all__ = ["mean_interval", "student_t_quantile", "wilson_interval"]

WILSON_ARGS_ERR = "wilson_interval needs integers 0 <= successes <= trials and trials >= 1, got {successes}/{trials}."
CONFIDENCE_ERR = "confidence must lie in (0, 1), got {confidence}."
QUANTILE_ERR = "student_t_quantile needs 0.5 <= p < 1 and df > 0, got p={p!r}, df={df!r}."


@lru_cache(maxsize=256)  # a report asks for the same few (confidence, seeds) pairs again and again
def student_t_quantile(p: float, df: float) -> float:
    """The ``p`` quantile (``0.5 <= p < 1``) of Student's t distribution with ``df`` degrees of freedom.

    Solved by bisection on the CDF, ``0.5 + integral_0^t pdf`` (Simpson's rule), to about 1e-9: no SciPy needed.
    Cached: about 6 ms a call otherwise.

    Examples:
        >>> round(student_t_quantile(0.975, 4), 4)  # 5 seeds
        2.7764
    """
    if not (0.5 <= p < 1.0 and df > 0):
        raise ValueError(QUANTILE_ERR.format(p=p, df=df))
    log_norm = math.lgamma((df + 1) / 2) - math.lgamma(df / 2) - 0.5 * math.log(df * math.pi)

    def mass_below(t: float) -> float:  # integral of the pdf over [0, t]
        x = torch.linspace(0.0, t, 4001, dtype=torch.float64)
        pdf = torch.exp(log_norm - (df + 1) / 2 * torch.log1p(x * x / df))
        weights = torch.ones_like(x)
        weights[1:-1:2], weights[2:-1:2] = 4.0, 2.0
        return float((weights * pdf).sum()) * t / 12000.0

    low, high = 0.0, 1.0
    while mass_below(high) < p - 0.5:
        low, high = high, high * 2.0
    for _ in range(60):
        middle = (low + high) / 2
        low, high = (middle, high) if mass_below(middle) < p - 0.5 else (low, middle)
    return (low + high) / 2


def mean_interval(values, *, confidence: float = 0.95) -> tuple[float, float]:
    """The Student-t confidence interval of the mean of ``values`` (e.g. one success rate per seed).

    NaNs for fewer than two values (no spread to estimate).

    Examples:
        >>> low, high = mean_interval([0.6, 0.8, 1.0])
        >>> round(low, 3), round(high, 3)
        (0.303, 1.297)
    """
    values = [float(v) for v in values]
    if not 0.0 < confidence < 1.0:
        raise ValueError(CONFIDENCE_ERR.format(confidence=confidence))
    if len(values) < 2:
        return math.nan, math.nan
    n = len(values)
    mean = sum(values) / n
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    half = student_t_quantile(0.5 + confidence / 2, n - 1) * sd / math.sqrt(n)
    return mean - half, mean + half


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
    if (
        isinstance(successes, bool)
        or isinstance(trials, bool)
        or int(successes) != successes
        or int(trials) != trials
        or not 0 <= successes <= trials
        or trials < 1
    ):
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

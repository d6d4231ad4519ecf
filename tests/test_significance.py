"""The exact tests and intervals the report judges claims with, against brute-force references: every relabelling
enumerated, every 2x2 table of the hypergeometric law, Holm's procedure as its step-down definition, and the bootstrap
interval's bounds, determinism and coverage."""

import itertools
import math
import random

import numpy as np
import pytest

from torchrl_lp.evaluation import bootstrap_band, bootstrap_interval, fisher_exact_test, holm_adjust, permutation_test


def brute_force_permutation(treated, control, alternative):
    """The fraction of relabellings whose treated sum is as extreme as the observed one, by enumeration."""
    pooled, n = [*treated, *control], len(treated)
    observed = round(sum(treated), 9)
    sums = [round(sum(pooled[i] for i in chosen), 9) for chosen in itertools.combinations(range(len(pooled)), n)]
    extreme = [s >= observed if alternative == "greater" else s <= observed for s in sums]
    return sum(extreme) / len(sums)


@pytest.mark.parametrize("seed", range(12))
def test_the_permutation_test_counts_every_relabelling(seed):
    rng = random.Random(seed)
    n_treated, n_control = rng.randint(1, 7), rng.randint(1, 7)
    # values on the test's 1e-3 grid, many ties (bimodal like per-seed success): the rounding changes nothing
    draw = lambda: rng.choice([0.0, 0.656, 1.0, round(rng.random(), 3)])  # noqa: E731
    treated, control = [draw() for _ in range(n_treated)], [draw() for _ in range(n_control)]
    for alternative in ("greater", "less"):
        expected = brute_force_permutation(treated, control, alternative)
        assert permutation_test(treated, control, alternative=alternative) == pytest.approx(expected, abs=1e-12)


def test_the_permutation_test_counts_from_the_smaller_group_either_way():
    treated, control = [0.9, 0.8], [0.1, 0.2, 0.85, 0.3, 0.4]
    assert permutation_test(treated, control) == pytest.approx(brute_force_permutation(treated, control, "greater"))
    assert permutation_test(control, treated, alternative="less") == pytest.approx(
        brute_force_permutation(control, treated, "less")
    )
    # 2 of the C(7, 2) = 21 labellings put at least this much in the treated group: (0.9, 0.8) and (0.9, 0.85)
    assert permutation_test(treated, control) == pytest.approx(2 / 21)


def test_the_permutation_test_of_0_1_values_is_fishers_test():
    for k_t, n_t, k_c, n_c in [(20, 20, 8, 20), (3, 5, 1, 5), (0, 4, 2, 6), (5, 5, 5, 5)]:
        treated = [1.0] * k_t + [0.0] * (n_t - k_t)
        control = [1.0] * k_c + [0.0] * (n_c - k_c)
        for alternative in ("greater", "less"):
            assert permutation_test(treated, control, alternative=alternative) == pytest.approx(
                fisher_exact_test(k_t, n_t, k_c, n_c, alternative=alternative), rel=1e-12
            )


def test_fisher_is_the_hypergeometric_tail_of_every_table():
    n_t, n_c = 6, 4
    for k_t in range(n_t + 1):
        for k_c in range(n_c + 1):
            # enumerate which of the 10 seeds are labelled treated: each labelling equally likely under the null
            outcomes = [1] * (k_t + k_c) + [0] * (n_t + n_c - k_t - k_c)
            labellings = list(itertools.combinations(range(n_t + n_c), n_t))
            counts = [sum(outcomes[i] for i in chosen) for chosen in labellings]
            assert fisher_exact_test(k_t, n_t, k_c, n_c) == pytest.approx(
                sum(c >= k_t for c in counts) / len(labellings)
            )
            assert fisher_exact_test(k_t, n_t, k_c, n_c, alternative="less") == pytest.approx(
                sum(c <= k_t for c in counts) / len(labellings)
            )


def test_the_issue_figure_mc_lp_against_mc_at_10000_episodes():
    assert fisher_exact_test(20, 20, 8, 20) == pytest.approx(2.2548e-5, rel=1e-4)  # the issue: "p = 2e-5"


def holm_rejections(p_values, alpha):
    """Holm's step-down procedure as defined: reject in increasing order while p_(i) <= alpha / (m - i)."""
    rejected, m = set(), len(p_values)
    for rank, index in enumerate(sorted(range(m), key=p_values.__getitem__)):
        if p_values[index] > alpha / (m - rank):
            break
        rejected.add(index)
    return rejected


@pytest.mark.parametrize("seed", range(20))
def test_holm_adjusted_p_values_reject_what_the_procedure_rejects(seed):
    rng = random.Random(seed)
    p_values = [rng.choice([rng.random(), rng.random() * 0.02, 0.01]) for _ in range(rng.randint(1, 8))]
    adjusted = holm_adjust(p_values)
    assert all(p <= a <= 1.0 for p, a in zip(p_values, adjusted))
    for alpha in (0.01, 0.05, 0.1):
        assert {i for i, a in enumerate(adjusted) if a <= alpha} == holm_rejections(p_values, alpha)


def test_the_bootstrap_interval_stays_inside_the_values_and_is_deterministic():
    bimodal = [0.0] * 6 + [1.0] * 14
    low, high = bootstrap_interval(bimodal)
    assert 0.0 <= low < 0.7 < high <= 1.0
    assert bootstrap_interval(bimodal) == (low, high), "the same values give the same interval"
    assert bootstrap_interval([1.0] * 19 + [0.99])[1] == 1.0
    # the demo's Student-t figures "[-0.248, 0.945]" and "[0.889, 1.024]" cannot happen
    for values in ([0.0, 0.0, 0.0, 0.656, 1.0], [0.99, 1.0, 1.0, 0.8, 1.0]):
        low, high = bootstrap_interval(values)
        assert min(values) <= low <= np.mean(values) <= high <= max(values)
    assert all(math.isnan(v) for v in bootstrap_interval([0.5]))


def test_the_bootstrap_interval_covers_the_mean_near_the_nominal_rate():
    rng = np.random.default_rng(0)
    trials = 300
    covered = sum(
        low <= 0.7 <= high
        for low, high in (bootstrap_interval(rng.binomial(1, 0.7, 40), resamples=2000, seed=i) for i in range(trials))
    )
    # percentile intervals under-cover a little at 40 values; far below 0.95 would be a broken interval
    assert 0.88 <= covered / trials <= 0.99


def test_the_band_is_the_interval_at_every_point():
    curves = np.array([[0.0, 0.5, 1.0], [1.0, 0.5, 1.0], [0.2, 0.5, 0.0], [0.9, 0.5, 1.0]])
    low, high = bootstrap_band(curves, resamples=500)
    for point in range(3):
        assert (low[point], high[point]) == pytest.approx(bootstrap_interval(curves[:, point], resamples=500))


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: permutation_test([], [1.0]), "treated needs at least one finite value"),
        (lambda: permutation_test([1.0], [math.nan]), "control needs at least one finite value"),
        (lambda: permutation_test([1.0], [0.0], alternative="two-sided"), "alternative must be one of"),
        (lambda: permutation_test([1.0], [0.0], resolution=0), "resolution must be a positive finite number, got 0"),
        (lambda: permutation_test([1.0] * 300, [0.0] * 300, resolution=1e-6), "pass a coarser resolution"),
        (lambda: fisher_exact_test(3, 2, 0, 2), r"treated=3/2"),
        (lambda: holm_adjust([0.5, 1.5]), r"p-values in \[0, 1\]"),
        (lambda: bootstrap_interval([0.1, 0.2], confidence=1.5), r"confidence must lie in \(0, 1\), got 1.5"),
        (lambda: bootstrap_interval([0.1, 0.2], resamples=0), "resamples must be a positive integer, got 0"),
        (lambda: bootstrap_band([[0.1, 0.2]]), r"shape \[n_seeds >= 2, n_points\], got \(1, 2\)"),
    ],
)
def test_bad_input_is_named(call, message):
    with pytest.raises(ValueError, match=message):
        call()

"""guardian_policy.experiment.stats against closed forms and brute-force references."""

import itertools
import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guardian_policy.experiment.stats import bootstrap_ci, fisher_exact_p, mann_whitney_p

# ---------------------------------------------------------------- bootstrap


def test_bootstrap_ci_of_normal_mean_matches_normal_theory():
    rng = np.random.default_rng(123)
    n, mu, sigma = 4000, 2.0, 3.0
    x = rng.normal(mu, sigma, n)
    lo, hi = bootstrap_ci(x, np.mean, n_boot=2000, seed=1)
    assert lo < mu < hi
    expected = 2 * 1.96 * sigma / math.sqrt(n)
    assert abs((hi - lo) - expected) / expected < 0.15


def test_bootstrap_ci_coverage_over_repeated_samples():
    # About 95% of intervals from independent samples must hold the true mean.
    rng = np.random.default_rng(7)
    hits = 0
    trials = 60
    for i in range(trials):
        x = rng.exponential(1.0, 200)  # skewed, true mean 1
        lo, hi = bootstrap_ci(x, np.mean, n_boot=1000, seed=i)
        hits += lo <= 1.0 <= hi
    assert 0.85 <= hits / trials <= 1.0


def test_bootstrap_ci_deterministic_and_seed_dependent():
    x = np.random.default_rng(0).normal(size=50)
    a = bootstrap_ci(x, n_boot=2000, seed=5)
    assert a == bootstrap_ci(x, n_boot=2000, seed=5)
    assert a != bootstrap_ci(x, n_boot=2000, seed=6)


def test_bootstrap_ci_level_widens_interval():
    x = np.random.default_rng(0).normal(size=100)
    lo90, hi90 = bootstrap_ci(x, n_boot=2000, level=0.90)
    lo99, hi99 = bootstrap_ci(x, n_boot=2000, level=0.99)
    assert lo99 < lo90 < hi90 < hi99


def test_bootstrap_ci_degenerate_samples():
    assert bootstrap_ci([0.7]) == (0.7, 0.7)
    assert bootstrap_ci([2.0] * 9, n_boot=50) == (2.0, 2.0)
    assert bootstrap_ci([True, True, True], n_boot=50) == (1.0, 1.0)


def test_bootstrap_ci_crash_fraction_stays_in_unit_interval():
    crashes = [True] * 3 + [False] * 17
    lo, hi = bootstrap_ci(crashes, n_boot=2000)
    assert 0.0 <= lo < 0.15 < hi <= 1.0


def test_bootstrap_ci_stat_without_axis_matches_vectorized():
    x = np.random.default_rng(3).normal(size=30)
    fast = bootstrap_ci(x, np.median, n_boot=300, seed=2)
    slow = bootstrap_ci(x, lambda s: float(np.median(s)), n_boot=300, seed=2)
    assert fast == pytest.approx(slow)


@pytest.mark.parametrize("kwargs, name", [
    ({"values": []}, "values"),
    ({"values": [1.0, float("nan")]}, "values"),
    ({"values": [[1.0, 2.0]]}, "values"),
    ({"values": [1.0, 2.0], "n_boot": 0}, "n_boot"),
    ({"values": [1.0, 2.0], "level": 1.0}, "level"),
    ({"values": [1.0, 2.0], "stat": 3}, "stat"),
])
def test_bootstrap_ci_rejects_bad_input(kwargs, name):
    with pytest.raises(ValueError, match=name):
        bootstrap_ci(**kwargs)


# ---------------------------------------------------------------- Fisher


def fisher_brute_force(k1: int, n1: int, k2: int, n2: int) -> float:
    """Sum of hypergeometric probabilities of tables no more likely than the observed one."""
    K, N = k1 + k2, n1 + n2

    def prob(x: int) -> Fraction:
        return Fraction(math.comb(n1, x) * math.comb(n2, K - x), math.comb(N, K))

    p_obs = prob(k1)
    support = range(max(0, K - n2), min(n1, K) + 1)
    # Exact rational arithmetic: ties are true ties, no tolerance needed.
    return float(sum(prob(x) for x in support if prob(x) <= p_obs))


def test_fisher_known_tables():
    # Lady tasting tea, 3 of 4 right: two-sided p = (1 + 16 + 16 + 1) / 70 = 17/35.
    assert fisher_exact_p(3, 4, 1, 4) == pytest.approx(17 / 35)
    # Identical rates: the observed table is the most likely one, so p = 1.
    assert fisher_exact_p(5, 10, 5, 10) == pytest.approx(1.0)
    # Paper-sized: 14 of 60 vs 28 of 60 crashes.
    assert fisher_exact_p(14, 60, 28, 60) == pytest.approx(fisher_brute_force(14, 60, 28, 60))
    # All crash vs none crash, 5 each: p = 2 / C(10, 5).
    assert fisher_exact_p(5, 5, 0, 5) == pytest.approx(2 / 252)


@settings(max_examples=150, deadline=None)
@given(st.integers(1, 14).flatmap(lambda n1: st.tuples(st.integers(0, n1), st.just(n1))),
       st.integers(1, 14).flatmap(lambda n2: st.tuples(st.integers(0, n2), st.just(n2))))
def test_fisher_matches_brute_force(s1, s2):
    (k1, n1), (k2, n2) = s1, s2
    p = fisher_exact_p(k1, n1, k2, n2)
    assert p == pytest.approx(fisher_brute_force(k1, n1, k2, n2), rel=1e-9, abs=1e-12)
    assert 0.0 <= p <= 1.0
    assert p == pytest.approx(fisher_exact_p(k2, n2, k1, n1))  # symmetric in the samples


@pytest.mark.parametrize("args, name", [
    ((-1, 5, 1, 5), "k1"),
    ((6, 5, 1, 5), "k1"),
    ((1, 5, 3, 2), "k2"),
    ((0, 0, 1, 5), "n1"),
    ((1, 5, 1, -2), "n2"),
    ((1.5, 5, 1, 5), "k1"),
])
def test_fisher_rejects_bad_counts(args, name):
    with pytest.raises(ValueError, match=name):
        fisher_exact_p(*args)


# ---------------------------------------------------------------- Mann-Whitney


def mwu_exact_brute_force(x: list[float], y: list[float]) -> float:
    """Exact two-sided p of U by enumerating every split of the pooled ranks (no ties)."""
    pooled = sorted(x + y)
    rank = {v: i + 1 for i, v in enumerate(pooled)}
    n1, n2 = len(x), len(y)
    u_obs = sum(rank[v] for v in x) - n1 * (n1 + 1) / 2
    us = [sum(c) - n1 * (n1 + 1) / 2 for c in itertools.combinations(range(1, n1 + n2 + 1), n1)]
    le = sum(u <= u_obs for u in us) / len(us)
    ge = sum(u >= u_obs for u in us) / len(us)
    return min(1.0, 2 * min(le, ge))


def test_mann_whitney_known_values():
    # Complete separation of 3 vs 3: P(U = 0) = 1 / C(6, 3) = 1/20, two-sided 0.1.
    assert mann_whitney_p([1, 2, 3], [4, 5, 6]) == pytest.approx(0.1)
    # One swap: U = 1, P(U <= 1) = 2/20, two-sided 0.2.
    assert mann_whitney_p([1, 2, 4], [3, 5, 6]) == pytest.approx(0.2)


def test_mann_whitney_large_sample_normal_approximation():
    # With ties the method is the tie-corrected normal approximation; compute it by hand.
    x = [0.0] * 20 + [0.5] * 25 + [1.0] * 15
    y = [0.0] * 10 + [0.5] * 25 + [1.0] * 25
    pooled = np.array(x + y)
    from scipy.stats import norm, rankdata

    r = rankdata(pooled)
    n1, n2 = len(x), len(y)
    u1 = r[:n1].sum() - n1 * (n1 + 1) / 2
    _, counts = np.unique(pooled, return_counts=True)
    n = n1 + n2
    var = n1 * n2 / 12 * ((n + 1) - (counts**3 - counts).sum() / (n * (n - 1)))
    z = (abs(u1 - n1 * n2 / 2) - 0.5) / math.sqrt(var)  # scipy's continuity correction
    assert mann_whitney_p(x, y) == pytest.approx(2 * norm.sf(z), rel=1e-9)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(-1000, 1000), min_size=2, max_size=12, unique=True),
       st.integers(1, 11))
def test_mann_whitney_matches_exact_enumeration(values, cut):
    # No ties and at most 12 values (never both samples > 8): scipy's "auto" is exact.
    cut = min(cut, len(values) - 1)
    x, y = [float(v) for v in values[:cut]], [float(v) for v in values[cut:]]
    assert mann_whitney_p(x, y) == pytest.approx(mwu_exact_brute_force(x, y), rel=1e-9)


def test_mann_whitney_edge_cases():
    assert math.isnan(mann_whitney_p([], [1.0, 2.0]))
    assert math.isnan(mann_whitney_p([1.0], []))
    assert mann_whitney_p([0.5] * 4, [0.5] * 7) == 1.0


def test_mann_whitney_rejects_nan():
    with pytest.raises(ValueError, match="y"):
        mann_whitney_p([1.0], [float("nan")])

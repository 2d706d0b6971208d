"""guardian_policy.experiment.stats against closed forms and brute-force references."""

import itertools
import math
from fractions import Fraction

import numpy as np
import pytest
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as st

from guardian_policy.experiment.stats import (
    bootstrap_ci,
    cliffs_delta,
    cluster_bootstrap_ci,
    cohens_d,
    fisher_exact_p,
    hodges_lehmann_shift,
    mann_whitney_n,
    mann_whitney_p,
    mann_whitney_power,
    paired_hodges_lehmann,
    relative_risk,
    risk_difference,
)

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


# ---------------------------------------------------------------- effect sizes


def test_risk_difference_and_relative_risk_on_tables_by_hand():
    # 3 of 10 crash against 1 of 5: 30% - 20% = 10 points, 30% / 20% = 1.5
    assert risk_difference(3, 10, 1, 5) == pytest.approx(0.1)
    assert relative_risk(3, 10, 1, 5) == pytest.approx(1.5)
    assert risk_difference(0, 4, 4, 4) == -1.0 and relative_risk(0, 4, 4, 4) == 0.0
    # no event in the baseline: infinitely more, or no ratio at all
    assert relative_risk(2, 7, 0, 3) == math.inf
    assert math.isnan(relative_risk(0, 7, 0, 3)) and risk_difference(0, 7, 0, 3) == 0.0


@pytest.mark.parametrize("args, match", [
    ((4, 3, 1, 2), "k1 must not exceed n1"),
    ((1, 2, 1, 0), "n2 must be at least 1"),
    ((-1, 2, 1, 2), "k1 must be a non-negative integer"),
    ((1.5, 2, 1, 2), "k1 must be a non-negative integer. Got 1.5"),
])
def test_rate_effects_reject_bad_counts(args, match):
    for fn in (risk_difference, relative_risk):
        with pytest.raises(ValueError, match=match):
            fn(*args)


def _brute_delta(x, y):
    gt = sum(a > b for a, b in itertools.product(x, y))
    lt = sum(a < b for a, b in itertools.product(x, y))
    return Fraction(gt - lt, len(x) * len(y))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(-4, 4), min_size=1, max_size=12),
       st.lists(st.integers(-4, 4), min_size=1, max_size=12))
def test_cliffs_delta_is_the_pairwise_count(x, y):
    # small integers: many ties, which count as neither greater nor smaller
    assert cliffs_delta(x, y) == pytest.approx(float(_brute_delta(x, y)), abs=1e-12)
    assert cliffs_delta(y, x) == pytest.approx(-cliffs_delta(x, y), abs=1e-12)


def test_cliffs_delta_extremes_and_empty():
    assert cliffs_delta([5, 6], [1, 2, 3]) == 1.0 and cliffs_delta([1], [2]) == -1.0
    assert cliffs_delta([1, 2], [1, 2]) == 0.0
    assert math.isnan(cliffs_delta([], [1.0]))
    with pytest.raises(ValueError, match="x must be finite"):
        cliffs_delta([1.0, math.nan], [1.0])


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-10, 10), min_size=1, max_size=9),
       st.lists(st.floats(-10, 10), min_size=1, max_size=9))
def test_hodges_lehmann_shift_is_the_median_of_pairwise_differences(x, y):
    shift, (lo, hi) = hodges_lehmann_shift(x, y)
    diffs = sorted(a - b for a, b in itertools.product(x, y))
    assert shift == pytest.approx(float(np.median(diffs)), abs=1e-12)
    assert diffs[0] <= lo <= shift <= hi <= diffs[-1]


def test_moses_interval_inverts_the_mann_whitney_test():
    # no ties: a shift s lies inside the interval exactly when x - s and y are not told apart
    # at the 5% level by the normal approximation without continuity correction
    rng = np.random.default_rng(3)
    x, y = rng.normal(1.0, 1.0, 23), rng.normal(0.0, 1.0, 17)
    shift, (lo, hi) = hodges_lehmann_shift(x, y)
    diffs = np.sort((x[:, None] - y[None, :]).ravel())
    k = math.floor(diffs.size / 2 - 1.959963984540054 * math.sqrt(23 * 17 * 41 / 12))
    assert (lo, hi) == (diffs[k], diffs[diffs.size - 1 - k])

    def p(s):
        return scipy.stats.mannwhitneyu(x - s, y, method="asymptotic", use_continuity=False).pvalue

    for end, outward in ((k, k - 1), (diffs.size - 1 - k, diffs.size - k)):
        inward = end + (1 if end == k else -1)
        assert p((diffs[end] + diffs[inward]) / 2) > 0.05
        assert p((diffs[end] + diffs[outward]) / 2) <= 0.05


def test_paired_hodges_lehmann_is_the_median_of_walsh_averages_and_inverts_wilcoxon():
    rng = np.random.default_rng(5)
    d = rng.normal(0.3, 1.0, 31)
    shift, (lo, hi) = paired_hodges_lehmann(d)
    walsh = np.sort([(a + b) / 2 for a, b in itertools.combinations_with_replacement(d, 2)])
    assert shift == pytest.approx(float(np.median(walsh)), abs=1e-12)
    k = math.floor(walsh.size / 2 - 1.959963984540054 * math.sqrt(31 * 32 * 63 / 24))
    assert (lo, hi) == (walsh[k], walsh[walsh.size - 1 - k])

    def p(s):
        return scipy.stats.wilcoxon(d - s, method="approx", correction=False).pvalue

    assert p((walsh[k] + walsh[k + 1]) / 2) > 0.05 and p((walsh[k] + walsh[k - 1]) / 2) <= 0.05
    assert paired_hodges_lehmann([2.0]) == (2.0, (2.0, 2.0))
    assert math.isnan(paired_hodges_lehmann([])[0])


def _reference_cluster_ci(x, y, cx, cy, effect, n_boot, seed):
    """The seed bootstrap spelt out: draw clusters, gather their values, compute the effect."""
    x, y, cx, cy = map(np.asarray, (x, y, cx, cy))
    labels = np.unique(np.concatenate([cx, cy]))
    picks = np.random.default_rng(seed).integers(0, labels.size, size=(n_boot, labels.size))
    boots = []
    for row in picks:
        xs = np.concatenate([x[cx == labels[g]] for g in row])
        ys = np.concatenate([y[cy == labels[g]] for g in row])
        if effect == "cliffs_delta":
            # pairs of values of two draws, or of one draw, never of two draws of one cluster
            score = pairs = 0
            for a, b in itertools.product(range(row.size), repeat=2):
                if a != b and row[a] == row[b]:
                    continue
                xa, yb = x[cx == labels[row[a]]], y[cy == labels[row[b]]]
                score += sum(np.sign(u - v) for u, v in itertools.product(xa, yb))
                pairs += xa.size * yb.size
            boots.append(score / pairs)
        elif effect == "difference":
            boots.append(xs.mean() - ys.mean())
        else:
            boots.append(xs.mean() / ys.mean())
    return tuple(np.percentile(boots, [2.5, 97.5]))


@pytest.mark.parametrize("effect", ["difference", "ratio", "cliffs_delta"])
def test_cluster_bootstrap_matches_resampling_the_clusters_by_hand(effect):
    # 6 seeds; the condition flies 3 profiles a seed, the baseline 1 (the guardian alone)
    rng = np.random.default_rng(11)
    seeds = np.arange(6)
    cx, cy = np.repeat(seeds, 3), seeds
    if effect == "cliffs_delta":
        x, y = rng.integers(0, 5, cx.size).astype(float), rng.integers(0, 5, cy.size).astype(float)
    else:
        x, y = (rng.random(cx.size) < 0.5).astype(float), np.array([1.0, 1, 0, 1, 1, 1])
    got = cluster_bootstrap_ci(x, y, cx, cy, effect, n_boot=300, seed=4)
    assert got == pytest.approx(_reference_cluster_ci(x, y, cx, cy, effect, 300, 4), abs=1e-12)


def test_cluster_bootstrap_keeps_the_pairing():
    # the same flights in both conditions: every resample shows no effect at all
    x = np.array([0.0, 1.0, 1.0, 0.0, 1.0])
    c = np.arange(5)
    assert cluster_bootstrap_ci(x, x, c, c, "difference", n_boot=200) == (0.0, 0.0)
    assert cluster_bootstrap_ci(x, x, c, c, "ratio", n_boot=200) == (1.0, 1.0)
    assert cluster_bootstrap_ci(x, x, c, c, "cliffs_delta", n_boot=200) == (0.0, 0.0)
    # crashing on every seed against the baseline's three of five: the interval of the
    # difference holds 0.4 and, every draw crashing at least as often, no negative value
    lo, hi = cluster_bootstrap_ci(np.ones(5), x, c, c, "difference", n_boot=500)
    assert 0.0 <= lo <= 0.4 <= hi <= 1.0


def test_cluster_bootstrap_ratio_with_zero_baseline_draws():
    # the baseline's one crash is left out of some draws: those ratios are infinite, and the
    # draws with no crash at all on either side (0 / 0) are left out
    x, y, c = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.arange(3)
    lo, hi = cluster_bootstrap_ci(x, y, c, c, "ratio", n_boot=400, seed=1)
    assert hi == math.inf and 0.0 <= lo < math.inf
    both_zero = np.zeros(3)
    assert all(math.isnan(v) for v in cluster_bootstrap_ci(both_zero, both_zero, c, c, "ratio", n_boot=50))


@pytest.mark.parametrize("kwargs, match", [
    (dict(effect="mean"), "effect must be one of"),
    (dict(x_clusters=[0, 1]), r"x_clusters must have one label per value, shape \(3,\)"),
    (dict(n_boot=0), "n_boot must be a positive integer"),
    (dict(level=1.0), "level must lie strictly between 0 and 1"),
    (dict(y=[]), "y must hold at least one value"),
])
def test_cluster_bootstrap_rejects_bad_arguments(kwargs, match):
    args = dict(x=[1.0, 0.0, 1.0], y=[0.0, 1.0, 1.0], x_clusters=[0, 1, 2], y_clusters=[0, 1, 2],
                effect="difference") | kwargs
    with pytest.raises(ValueError, match=match):
        cluster_bootstrap_ci(**args)


def test_attention_analysis_effects_pair_the_frames():
    from guardian_policy.experiment.attention_analysis import paired_effects

    # 0.499 against 0.486 on every frame, with frame-to-frame spread far larger than that:
    # a clear paired shift of 0.013, and two distributions that overlap almost wholly
    rng = np.random.default_rng(2)
    y = rng.uniform(0.2, 0.8, 260)
    x = y + 0.013 + rng.normal(0.0, 0.002, 260)
    e = paired_effects(x, y, n_boot=500)
    assert e["hl_shift"] == pytest.approx(paired_hodges_lehmann(x - y)[0])
    assert e["hl_ci"][0] < 0.013 < e["hl_ci"][1] and e["hl_ci"][1] - e["hl_ci"][0] < 0.001
    assert e["cliffs_delta"] == pytest.approx(cliffs_delta(x, y)) and abs(e["cliffs_delta"]) < 0.1
    lo, hi = e["cliffs_delta_ci"]
    assert lo <= e["cliffs_delta"] <= hi
    assert paired_effects(np.array([]), np.array([]))["hl_shift"] is None


# ---------------------------------------------------------------- planning


def test_cohens_d_of_the_papers_field_table():
    # Yin et al.'s field test: max(d) 1.03 +- 0.55 m alone, 0.86 +- 0.62 m with the guardian
    assert cohens_d(1.03, 0.55, 0.86, 0.62) == pytest.approx(0.17 / math.sqrt((0.55**2 + 0.62**2) / 2))
    assert cohens_d(1.0, 1.0, 1.0, 1.0) == 0.0
    with pytest.raises(ValueError, match="both standard deviations"):
        cohens_d(1.0, 0.0, 2.0, 0.0)


@pytest.mark.parametrize("d", [0.29, 0.9])
def test_mann_whitney_n_reaches_its_power_in_simulation(d):
    n = mann_whitney_n(d, power=0.8)
    assert mann_whitney_power(n, d) >= 0.8 > mann_whitney_power(n - 1, d)
    # Monte Carlo: 2000 experiments of two normal groups shifted by d; the share that the
    # two-sided test finds at alpha 0.05 is the power (standard error ~0.009). Noether's
    # approximation errs on the safe side at small n: 0.84 at n = 24 (d = 0.9), 0.80 at n = 199
    rng = np.random.default_rng(0)
    x = rng.normal(d, 1.0, size=(2000, n))
    y = rng.normal(0.0, 1.0, size=(2000, n))
    p = scipy.stats.mannwhitneyu(x, y, alternative="two-sided", axis=1).pvalue
    assert 0.78 <= np.mean(p < 0.05) <= 0.87


def test_mann_whitney_power_grows_with_n_and_effect():
    assert mann_whitney_power(10, 0.5) < mann_whitney_power(40, 0.5) < mann_whitney_power(40, 1.0)
    assert mann_whitney_power(40, -0.5) == mann_whitney_power(40, 0.5)
    with pytest.raises(ValueError, match="effect_size"):
        mann_whitney_n(0.0)
    with pytest.raises(ValueError, match="power"):
        mann_whitney_n(0.5, power=1.0)
    with pytest.raises(ValueError, match="n_per_group"):
        mann_whitney_power(1, 0.5)

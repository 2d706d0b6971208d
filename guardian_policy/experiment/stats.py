"""Statistics for the paper experiment: bootstrap intervals and two-sample tests.

- :func:`bootstrap_ci`: percentile bootstrap confidence interval of any statistic.
- :func:`fisher_exact_p`: two-sided Fisher exact test on two crash counts (the paper
  compares failure rates with and without the guardian).
- :func:`mann_whitney_p`: two-sided Mann-Whitney U test on two reward samples (rewards
  are bounded and far from normal, so a rank test rather than a t-test).

Effect sizes, so that a p-value never stands without the size of what it tests:

- :func:`risk_difference`, :func:`relative_risk`: of two event rates (beside Fisher's test);
- :func:`cliffs_delta`, :func:`hodges_lehmann_shift`: of two samples (beside Mann-Whitney's),
  scale-free and in the samples' units; :func:`paired_hodges_lehmann` for paired
  differences (beside Wilcoxon's signed-rank test);
- :func:`cluster_bootstrap_ci`: their intervals where the samples are paired through shared
  clusters (the experiment's seeds, the attention analysis's frames).

Planning, so that an experiment is sized before it flies:

- :func:`cohens_d`: a standardized effect from two published means and standard deviations;
- :func:`mann_whitney_power`, :func:`mann_whitney_n`: the power of Mann-Whitney's test at a
  sample size, and the sample size for a power (Noether 1987).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable

import numpy as np
import scipy.stats

# Bootstrap resamples are drawn in chunks of at most this many values, so that a large
# sample times 10k resamples never allocates gigabytes at once.
_CHUNK_VALUES = 4_000_000


def _as_sample(values: object, name: str, *, allow_empty: bool) -> np.ndarray:
    """1-D finite float array from ``values``, or a ValueError naming ``name``."""
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a 1-D sequence of numbers. Got {values!r}.") from err
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, shape (n,). Got shape {arr.shape}.")
    if not allow_empty and arr.size == 0:
        raise ValueError(f"{name} must hold at least one value. Got an empty sequence.")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite; drop nan/inf first. Got {arr.tolist()}.")
    return arr


def bootstrap_ci(values: object, stat: Callable[..., object] = np.mean, n_boot: int = 10000,
                 level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of ``stat(values)``.

    Draws ``n_boot`` resamples of ``values`` with replacement, evaluates ``stat`` on each
    and returns the ``(1 - level) / 2`` and ``(1 + level) / 2`` percentiles. The result is
    a deterministic function of ``(values, stat, n_boot, level, seed)``.

    Args:
        values: sample, shape ``(n,)``, n >= 1, finite. Booleans are fine (crash flags:
            the interval of their mean is that of the crash fraction).
        stat: statistic. Called as ``stat(samples, axis=1)`` on ``(b, n)`` resamples when it
            accepts ``axis`` (numpy reductions do; this is the fast path), otherwise once
            per resample on ``(n,)``.
        n_boot: number of resamples, >= 1.
        level: coverage, strictly between 0 and 1.
        seed: seed of the resampling generator.

    Returns:
        ``(lo, hi)`` floats, ``lo <= hi``. For n = 1 or all-equal data both equal the value.
    """
    arr = _as_sample(values, "values", allow_empty=False)
    if not callable(stat):
        raise ValueError(f"stat must be callable, e.g. np.mean. Got {stat!r}.")
    if isinstance(n_boot, bool) or not isinstance(n_boot, numbers.Integral) or n_boot < 1:
        raise ValueError(f"n_boot must be a positive integer. Got {n_boot!r}.")
    if not isinstance(level, numbers.Real) or not 0.0 < float(level) < 1.0:
        raise ValueError(f"level must lie strictly between 0 and 1, e.g. 0.95. Got {level!r}.")
    n = arr.size
    if n == 1 or np.all(arr == arr[0]):
        # Every resample is the same sample; skip the work (and stat's rounding noise).
        v = float(np.asarray(stat(arr)))
        return v, v
    rng = np.random.default_rng(seed)
    chunk = max(1, _CHUNK_VALUES // n)
    boots = np.empty(int(n_boot))
    for start in range(0, int(n_boot), chunk):
        b = min(chunk, int(n_boot) - start)
        samples = arr[rng.integers(0, n, size=(b, n))]  # (b, n)
        try:
            out = np.asarray(stat(samples, axis=1), dtype=float)
        except TypeError:
            out = np.array([float(np.asarray(stat(s))) for s in samples])
        if out.shape != (b,):
            raise ValueError(f"stat must reduce a sample to one number. stat(samples, axis=1) "
                             f"on shape {(b, n)} gave shape {out.shape}.")
        boots[start:start + b] = out
    alpha = (1.0 - float(level)) / 2.0
    lo, hi = np.percentile(boots, [100.0 * alpha, 100.0 * (1.0 - alpha)])
    return float(lo), float(hi)


def _count(value: object, name: str) -> int:
    """Non-negative integer count, or a ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        if isinstance(value, numbers.Real) and float(value).is_integer():
            value = int(value)
        else:
            raise ValueError(f"{name} must be a non-negative integer. Got {value!r}.")
    if value < 0:
        raise ValueError(f"{name} must be a non-negative integer. Got {value!r}.")
    return int(value)


def _two_counts(k1: object, n1: object, k2: object, n2: object) -> tuple[int, int, int, int]:
    """Two samples' event counts and sizes, checked: ``0 <= k <= n``, ``n >= 1``."""
    k1, n1, k2, n2 = (_count(v, name) for v, name in ((k1, "k1"), (n1, "n1"), (k2, "k2"), (n2, "n2")))
    for k, n, kn, nn in ((k1, n1, "k1", "n1"), (k2, n2, "k2", "n2")):
        if n == 0:
            raise ValueError(f"{nn} must be at least 1 (an empty sample has no rate). Got 0.")
        if k > n:
            raise ValueError(f"{kn} must not exceed {nn}. Got {kn}={k} > {nn}={n}.")
    return k1, n1, k2, n2


def fisher_exact_p(k1: int, n1: int, k2: int, n2: int) -> float:
    """Two-sided Fisher exact p-value for ``k1`` of ``n1`` against ``k2`` of ``n2``.

    The 2x2 table is ``[[k1, n1 - k1], [k2, n2 - k2]]`` (e.g. crashes / safe flights of two
    conditions); the p-value sums the hypergeometric probabilities of all tables with
    the same margins that are no more likely than the observed one.

    Args:
        k1: events in sample 1, ``0 <= k1 <= n1``.
        n1: size of sample 1, >= 1.
        k2: events in sample 2, ``0 <= k2 <= n2``.
        n2: size of sample 2, >= 1.

    Returns:
        p in [0, 1].
    """
    k1, n1, k2, n2 = _two_counts(k1, n1, k2, n2)
    _, p = scipy.stats.fisher_exact([[k1, n1 - k1], [k2, n2 - k2]], alternative="two-sided")
    return float(min(1.0, p))


def mann_whitney_p(x: object, y: object) -> float:
    """Two-sided Mann-Whitney U p-value of samples ``x`` and ``y``.

    scipy's ``method="auto"``: exact distribution for small samples without ties, normal
    approximation with tie correction otherwise.

    Args:
        x: sample 1, shape ``(n1,)``, finite.
        y: sample 2, shape ``(n2,)``, finite.

    Returns:
        p in [0, 1]; nan when either sample is empty (no test possible), 1.0 when every
        value of both samples is the same (scipy would return nan: zero rank variance).
    """
    xa = _as_sample(x, "x", allow_empty=True)
    ya = _as_sample(y, "y", allow_empty=True)
    if xa.size == 0 or ya.size == 0:
        return float("nan")
    both = np.concatenate([xa, ya])
    if np.all(both == both[0]):
        return 1.0
    res = scipy.stats.mannwhitneyu(xa, ya, alternative="two-sided", method="auto")
    return float(min(1.0, res.pvalue))


# ---------------------------------------------------------------- planning


def cohens_d(mean1: float, sd1: float, mean2: float, sd2: float) -> float:
    """Standardized difference ``(mean1 - mean2) / sqrt((sd1^2 + sd2^2) / 2)`` of two groups of
    equal size, from published means and standard deviations.

    Raises:
        ValueError: a value that is not finite, or both standard deviations zero.
    """
    values = (mean1, sd1, mean2, sd2)
    if not all(isinstance(v, numbers.Real) and math.isfinite(v) for v in values) or min(sd1, sd2) < 0:
        raise ValueError(f"cohens_d needs finite means and non-negative standard deviations. Got {values}.")
    pooled = math.sqrt((sd1 * sd1 + sd2 * sd2) / 2)
    if pooled == 0:
        raise ValueError("cohens_d: both standard deviations are zero.")
    return (mean1 - mean2) / pooled


def _check_planning(effect_size: object, alpha: object) -> None:
    if not (isinstance(effect_size, numbers.Real) and math.isfinite(effect_size) and effect_size != 0):
        raise ValueError(f"effect_size must be a finite non-zero number. Got {effect_size!r}.")
    if not (isinstance(alpha, numbers.Real) and 0 < alpha < 1):
        raise ValueError(f"alpha must be in (0, 1). Got {alpha!r}.")


def mann_whitney_power(n_per_group: int, effect_size: float, alpha: float = 0.05) -> float:
    """Power of the two-sided Mann-Whitney U test of two groups of ``n_per_group`` when the
    groups are normal with standardized shift ``effect_size`` (Cohen's d).

    Noether's (1987, JASA 82) normal approximation: ``P(X > Y) = Phi(d / sqrt 2)`` and
    ``z = sqrt(3 N) |P(X > Y) - 1/2| - z_(1 - alpha/2)`` with ``N = 2 n_per_group``.

    Raises:
        ValueError: ``n_per_group`` below 2, a zero or non-finite effect, ``alpha`` outside (0, 1).
    """
    _check_planning(effect_size, alpha)
    n = _count(n_per_group, "n_per_group")
    if n < 2:
        raise ValueError(f"n_per_group must be at least 2. Got {n}.")
    p = scipy.stats.norm.cdf(abs(effect_size) / math.sqrt(2))
    z = math.sqrt(3 * 2 * n) * (p - 0.5) - scipy.stats.norm.ppf(1 - alpha / 2)
    return float(scipy.stats.norm.cdf(z))


def mann_whitney_n(effect_size: float, power: float = 0.8, alpha: float = 0.05) -> int:
    """Smallest group size at which :func:`mann_whitney_power` reaches ``power``.

    Raises:
        ValueError: a zero or non-finite effect, ``power`` or ``alpha`` outside (0, 1).
    """
    _check_planning(effect_size, alpha)
    if not (isinstance(power, numbers.Real) and 0 < power < 1):
        raise ValueError(f"power must be in (0, 1). Got {power!r}.")
    p = scipy.stats.norm.cdf(abs(effect_size) / math.sqrt(2))
    z = scipy.stats.norm.ppf(1 - alpha / 2) + scipy.stats.norm.ppf(power)
    n = max(2, math.ceil(z * z / (6 * (p - 0.5) ** 2)))
    while mann_whitney_power(n, effect_size, alpha) < power:  # guard the ceil against rounding
        n += 1
    return n


# ---------------------------------------------------------------- effect sizes


def risk_difference(k1: int, n1: int, k2: int, n2: int) -> float:
    """Risk difference ``k1 / n1 - k2 / n2`` (e.g. crash rate of a condition minus the baseline's).

    Arguments as :func:`fisher_exact_p`. Returns a float in [-1, 1].
    """
    k1, n1, k2, n2 = _two_counts(k1, n1, k2, n2)
    return k1 / n1 - k2 / n2


def relative_risk(k1: int, n1: int, k2: int, n2: int) -> float:
    """Relative risk ``(k1 / n1) / (k2 / n2)``.

    Arguments as :func:`fisher_exact_p`. Returns a float >= 0; inf when only sample 2 has no
    event, nan when neither has one (no ratio of two zero rates).
    """
    k1, n1, k2, n2 = _two_counts(k1, n1, k2, n2)
    r1, r2 = k1 / n1, k2 / n2
    if r2 == 0.0:
        return float("nan") if r1 == 0.0 else float("inf")
    return r1 / r2


def _pair_scores(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``(n1, n2)``: 1 where ``x_i > y_j``, 0.5 on ties, 0 below (the Mann-Whitney kernel)."""
    return (np.sign(x[:, None] - y[None, :]) + 1.0) / 2.0


def cliffs_delta(x: object, y: object) -> float:
    """Cliff's delta ``P(X > Y) - P(X < Y)`` over all pairs of the two samples.

    Equals ``2 U / (n1 n2) - 1`` with ``U`` the Mann-Whitney statistic of ``x`` (ties count
    half), so it is the effect size of :func:`mann_whitney_p`: 0 for complete overlap, +-1
    when every value of one sample exceeds every value of the other.

    Args:
        x: sample 1, shape ``(n1,)``, finite.
        y: sample 2, shape ``(n2,)``, finite.

    Returns:
        delta in [-1, 1]; nan when either sample is empty.
    """
    xa = _as_sample(x, "x", allow_empty=True)
    ya = _as_sample(y, "y", allow_empty=True)
    if xa.size == 0 or ya.size == 0:
        return float("nan")
    # ranks instead of the n1 x n2 pairs: U of x from its rank sum
    ranks = scipy.stats.rankdata(np.concatenate([xa, ya]))
    u = ranks[: xa.size].sum() - xa.size * (xa.size + 1) / 2.0
    return float(2.0 * u / (xa.size * ya.size) - 1.0)


def _z(level: object) -> float:
    if not isinstance(level, numbers.Real) or not 0.0 < float(level) < 1.0:
        raise ValueError(f"level must lie strictly between 0 and 1, e.g. 0.95. Got {level!r}.")
    return float(scipy.stats.norm.ppf((1.0 + float(level)) / 2.0))


def _order_interval(values: np.ndarray, var: float, level: float) -> tuple[float, float]:
    """``(v_(k+1), v_(N-k))`` of the sorted ``values``, ``k = floor(N/2 - z sqrt(var))``:
    the distribution-free interval of a median of pairwise values that inverts a rank test
    whose statistic has variance ``var`` (normal approximation, no tie correction)."""
    v = np.sort(values)
    k = max(0, math.floor(v.size / 2.0 - _z(level) * math.sqrt(var)))
    k = min(k, (v.size - 1) // 2)
    return float(v[k]), float(v[v.size - 1 - k])


def hodges_lehmann_shift(x: object, y: object, level: float = 0.95) -> tuple[float, tuple[float, float]]:
    """Hodges-Lehmann shift of ``x`` against ``y``: the median of all ``x_i - y_j``.

    The location shift that goes with :func:`mann_whitney_p`, in the samples' units. Its
    interval is Moses': the order statistics of the ``n1 n2`` differences at the Mann-Whitney
    test's critical value (normal approximation), so it excludes 0 about when that test
    rejects at ``1 - level``; like the test it treats the samples as independent.

    Args:
        x: sample 1, shape ``(n1,)``, finite.
        y: sample 2, shape ``(n2,)``, finite.
        level: coverage of the interval, strictly between 0 and 1.

    Returns:
        ``(shift, (lo, hi))``; all nan when either sample is empty.
    """
    xa = _as_sample(x, "x", allow_empty=True)
    ya = _as_sample(y, "y", allow_empty=True)
    _z(level)
    if xa.size == 0 or ya.size == 0:
        return float("nan"), (float("nan"), float("nan"))
    diffs = (xa[:, None] - ya[None, :]).ravel()  # (n1 n2,)
    n1, n2 = xa.size, ya.size
    return float(np.median(diffs)), _order_interval(diffs, n1 * n2 * (n1 + n2 + 1) / 12.0, level)


def paired_hodges_lehmann(d: object, level: float = 0.95) -> tuple[float, tuple[float, float]]:
    """Hodges-Lehmann estimate of paired differences ``d``: the median of the Walsh averages
    ``(d_i + d_j) / 2``, ``i <= j``.

    The shift that goes with the Wilcoxon signed-rank test; its interval is the order
    statistics of the Walsh averages at that test's critical value (normal approximation).

    Args:
        d: paired differences, shape ``(n,)``, finite.
        level: coverage of the interval, strictly between 0 and 1.

    Returns:
        ``(shift, (lo, hi))``; all nan when ``d`` is empty.
    """
    da = _as_sample(d, "d", allow_empty=True)
    _z(level)
    if da.size == 0:
        return float("nan"), (float("nan"), float("nan"))
    i, j = np.triu_indices(da.size)
    walsh = (da[i] + da[j]) / 2.0  # (n (n + 1) / 2,)
    n = da.size
    return float(np.median(walsh)), _order_interval(walsh, n * (n + 1) * (2 * n + 1) / 24.0, level)


BOOTSTRAP_EFFECTS = ("difference", "ratio", "cliffs_delta")
"""Effects :func:`cluster_bootstrap_ci` resamples: ``mean(x) - mean(y)``, ``mean(x) / mean(y)``
(of 0/1 flags: risk difference and relative risk) and :func:`cliffs_delta`."""


def _percentile_interval(boots: np.ndarray, level: float) -> tuple[float, float]:
    """numpy's linear percentiles of the defined (non-nan) resamples; two infinite
    neighbours give inf where numpy's interpolation would give nan."""
    b = np.sort(boots[~np.isnan(boots)])
    if b.size == 0:
        return float("nan"), float("nan")
    alpha = (1.0 - level) / 2.0
    out = []
    for q in (alpha, 1.0 - alpha):
        pos = q * (b.size - 1)
        i = math.floor(pos)
        j = min(i + 1, b.size - 1)
        f = pos - i
        out.append(float(b[i] if f == 0.0 or b[i] == b[j] else b[i] + (b[j] - b[i]) * f))
    return out[0], out[1]


def cluster_bootstrap_ci(x: object, y: object, x_clusters: object, y_clusters: object,
                         effect: str, n_boot: int = 10000, level: float = 0.95,
                         seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of an effect of ``x`` against ``y`` over shared clusters.

    Paired designs share their clusters (the experiment's flights: every condition flies
    the same seeds, with the same canyons and pilot noise): a resample draws clusters with
    replacement, and every value of a drawn cluster enters, in both samples, as often as
    the cluster was drawn. The pairing thus stays in every resample, as it is in the data.
    Cliff's delta counts the pairs of values across draws, and within one draw, but not
    between two draws of the same cluster (they would repeat its within-cluster pairs).

    Args:
        x: sample 1, shape ``(n1,)``, finite.
        y: sample 2, shape ``(n2,)``, finite.
        x_clusters: cluster label of each value of ``x``, shape ``(n1,)`` (e.g. seeds).
        y_clusters: the same for ``y``; the clusters drawn are those of either sample.
        effect: one of :data:`BOOTSTRAP_EFFECTS`.
        n_boot: number of resamples, >= 1.
        level: coverage, strictly between 0 and 1.
        seed: seed of the resampling generator.

    Returns:
        ``(lo, hi)``; resamples where the effect is undefined (a ratio of two zero rates, an
        empty sample) are left out; ``(nan, nan)`` when every one is.
    """
    xa = _as_sample(x, "x", allow_empty=False)
    ya = _as_sample(y, "y", allow_empty=False)
    xc, yc = np.asarray(x_clusters), np.asarray(y_clusters)
    for name, c, a in (("x_clusters", xc, xa), ("y_clusters", yc, ya)):
        if c.shape != a.shape:
            raise ValueError(f"{name} must have one label per value, shape {a.shape}. Got shape {c.shape}.")
    if effect not in BOOTSTRAP_EFFECTS:
        raise ValueError(f"effect must be one of {list(BOOTSTRAP_EFFECTS)}. Got {effect!r}.")
    if isinstance(n_boot, bool) or not isinstance(n_boot, numbers.Integral) or n_boot < 1:
        raise ValueError(f"n_boot must be a positive integer. Got {n_boot!r}.")
    _z(level)
    labels, inv = np.unique(np.concatenate([xc, yc]), return_inverse=True)
    gx, gy = inv[: xa.size], inv[xa.size:]
    G = labels.size
    # per-cluster sufficient statistics: a resample is a vector of cluster multiplicities
    size_x, size_y = np.bincount(gx, minlength=G), np.bincount(gy, minlength=G)  # (G,)
    sum_x, sum_y = np.bincount(gx, xa, G), np.bincount(gy, ya, G)  # (G,)
    if effect == "cliffs_delta":
        one_x, one_y = np.eye(G)[gx], np.eye(G)[gy]  # (n1, G), (n2, G)
        u = one_x.T @ _pair_scores(xa, ya) @ one_y  # (G, G): U between cluster g of x and h of y
    rng = np.random.default_rng(seed)
    boots = np.empty(int(n_boot))
    chunk = max(1, _CHUNK_VALUES // G)
    with np.errstate(divide="ignore", invalid="ignore"):
        for start in range(0, int(n_boot), chunk):
            b = min(chunk, int(n_boot) - start)
            picks = rng.integers(0, G, size=(b, G)) + G * np.arange(b)[:, None]
            m = np.bincount(picks.ravel(), minlength=b * G).reshape(b, G).astype(float)  # (b, G)
            n1, n2 = m @ size_x, m @ size_y  # (b,)
            if effect == "cliffs_delta":
                # a cluster drawn twice does not pair with its own copy: those pairs would be
                # its within-cluster pairs again (x_g against y_g), which a draw of another
                # cluster would not repeat, and would pull every resample towards them
                twice = m * m - m  # (b, G) copy pairs per cluster
                num = np.einsum("bg,gh,bh->b", m, u, m) - twice @ np.diag(u)
                den = n1 * n2 - twice @ (size_x * size_y)
                out = 2.0 * num / den - 1.0
            else:
                r1, r2 = (m @ sum_x) / n1, (m @ sum_y) / n2
                out = r1 - r2 if effect == "difference" else np.where(
                    r2 == 0.0, np.where(r1 == 0.0, np.nan, np.inf), r1 / r2)
            boots[start:start + b] = out
    return _percentile_interval(boots, float(level))

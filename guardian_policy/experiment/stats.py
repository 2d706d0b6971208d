"""Statistics for the paper experiment: bootstrap intervals and two-sample tests.

- :func:`bootstrap_ci`: percentile bootstrap confidence interval of any statistic.
- :func:`fisher_exact_p`: two-sided Fisher exact test on two crash counts (the paper
  compares failure rates with and without the guardian).
- :func:`mann_whitney_p`: two-sided Mann-Whitney U test on two reward samples (rewards
  are bounded and far from normal, so a rank test rather than a t-test).
"""

from __future__ import annotations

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
    k1, n1, k2, n2 = (_count(v, name) for v, name in ((k1, "k1"), (n1, "n1"), (k2, "k2"), (n2, "n2")))
    for k, n, kn, nn in ((k1, n1, "k1", "n1"), (k2, n2, "k2", "n2")):
        if n == 0:
            raise ValueError(f"{nn} must be at least 1 (an empty sample has no rate). Got 0.")
        if k > n:
            raise ValueError(f"{kn} must not exceed {nn}. Got {kn}={k} > {nn}={n}.")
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

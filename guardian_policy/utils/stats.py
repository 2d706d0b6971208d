"""Small statistics shared by evaluation and reports."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any


def wilson_interval(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n`` (95% for the default ``z``).

    Better than the normal approximation at the small counts and extreme rates of crash
    statistics (it never leaves [0, 1]). ``(nan, nan)`` for ``n = 0``.
    """
    if n <= 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


RATE_KEYS = ("crash", "success")
"""Per-episode flags that :func:`agreement_with_stored` compares as rates (Fisher's exact test)."""
MEAN_KEYS = ("reward",)
"""Per-episode values that it compares as means (Welch's t-test)."""


def agreement_with_stored(stored: Sequence[Mapping[str, Any]], flown: Sequence[Mapping[str, Any]]
                          ) -> dict[str, float]:
    """Two-sided p-values that two sets of episode records come from the same policy and env.

    Closed-loop flights are chaotic: on another CPU a seed can give another flight, so a
    model card's per-episode records are not repeated one by one, only in distribution.
    Each of :data:`RATE_KEYS` that every record holds is compared as a rate (Fisher's exact
    test on the 2 x 2 table), each of :data:`MEAN_KEYS` as a mean (Welch's t-test, 1.0 when
    both sets are constant and equal).

    Args:
        stored: the records the figures were computed from (e.g. ``training_summary.json``'s
            ``test_closed_loop.per_episode``).
        flown: records of new flights of the same policy on the same env (any seeds).

    Returns:
        ``{key: p}`` for each key compared; a small p (say below 0.001) says the new flights
        do not fly as the stored ones did.
    """
    # scipy.stats takes a second to import; only the statistics need it
    from scipy import stats

    if not stored or not flown:
        raise ValueError(f"stored and flown must each hold at least one record. Got "
                         f"{len(stored)} and {len(flown)}.")
    out: dict[str, float] = {}
    for key in RATE_KEYS:
        if all(key in r for r in stored) and all(key in r for r in flown):
            a, b = sum(bool(r[key]) for r in stored), sum(bool(r[key]) for r in flown)
            table = [[a, len(stored) - a], [b, len(flown) - b]]
            out[key] = float(stats.fisher_exact(table).pvalue)
    for key in MEAN_KEYS:
        if all(key in r for r in stored) and all(key in r for r in flown):
            x = [float(r[key]) for r in stored]
            y = [float(r[key]) for r in flown]
            if len(x) < 2 or len(y) < 2:
                raise ValueError(f"stored and flown must each hold two records or more to compare "
                                 f"{key!r} means. Got {len(x)} and {len(y)}.")
            if max(x) == min(x) and max(y) == min(y):
                out[key] = 1.0 if x[0] == y[0] else 0.0
            else:
                out[key] = float(stats.ttest_ind(x, y, equal_var=False).pvalue)
    if not out:
        raise ValueError(f"stored and flown share none of {RATE_KEYS + MEAN_KEYS}: nothing to compare.")
    return out

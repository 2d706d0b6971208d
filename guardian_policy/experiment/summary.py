"""Per-condition figures of the paper experiment, computed from episode records.

:func:`summarize` turns the runner's episode records (one dict per flight; their keys are
listed in :mod:`guardian_policy.experiment.results`) into the per-condition table,
the tests against ``pilot_alone`` (and those of the gating controls against
``attention_gated_gaze``), each with its effect size, and the per-profile breakdown of
``results.json``;
:func:`sweep_summary` does the same for the ``d_f`` threshold sweep. :func:`to_jsonable`
turns the result into strict JSON (nan -> null).

Effect sizes stand beside every p-value: the risk difference and relative risk beside
Fisher's test, Cliff's delta and the Hodges-Lehmann shift beside Mann-Whitney's. Their
intervals resample seeds (:func:`~guardian_policy.experiment.stats.cluster_bootstrap_ci`):
paired flights share a seed's canyon and pilot noise, so a resampled seed brings all its
flights of both conditions; the Hodges-Lehmann interval is Moses' (the Mann-Whitney test's
own, for independent samples, as the test is).

Figures are independent of the order of the records: records are put in a canonical
order (condition, profile, seed, d_f) before any bootstrap, so that merging partial runs
reproduces a single run exactly.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from guardian_policy.experiment.stats import (
    bootstrap_ci,
    cliffs_delta,
    cluster_bootstrap_ci,
    fisher_exact_p,
    hodges_lehmann_shift,
    mann_whitney_p,
    relative_risk,
    risk_difference,
)
from guardian_policy.training.evaluation import FIGURES

CONDITIONS: tuple[str, ...] = (
    "pilot_alone",
    "guardian_alone",
    "attention_gated_gaze",
    "attention_gated_saliency",
    "linear_blend",
    "risk_filter",
    "random_gating",
    "gaze_presence_gating",
    "gaze_distance_only",
)
"""Experimental conditions in report order; the baseline of every test is ``pilot_alone``."""

BASELINE = "pilot_alone"

GAZE_BASELINE = "attention_gated_gaze"
GAZE_CONTROLS: tuple[str, ...] = ("random_gating", "gaze_presence_gating", "gaze_distance_only")
"""Controls of the paper's switch, tested against ``attention_gated_gaze`` too: when it
intervenes (``random_gating``: at its rate, at random times), and which of its two triggers
does it (``gaze_presence_gating``: only gaze missing beyond ``max_stale_s``;
``gaze_distance_only``: only the distance of the two attention centers)."""

# The paper's simulation table (6 people x 10 rounds). The table labels its two std
# columns separately: 0.38 is the std of the humans flying alone, 0.47 the std with the
# guardian. Risk level is the failure rate within the same flying distance: 46% alone
# against 23% with the guardian, p = 0.0004 for that difference.
PAPER: dict[str, Any] = {
    "pilot_alone": {"reward_mean": 0.31, "reward_std": 0.38, "risk_level": 0.46},
    "attention_gated_gaze": {"reward_mean": 0.49, "reward_std": 0.47, "risk_level": 0.23},
    "source": "Yin et al., Table 'Experimental results in simulation' (6 people x 10 rounds "
              "with / without guardian); their reward scale differs from CanyonRun's",
    "p_risk": 0.0004,
}

# The paper's real-drone table (Yin et al., "Experimental results in field test"): six people
# x 16 flights from four start points, 8 alone and 8 with the guardian, to a red chair.
# max(d): largest distance of the flown trace from the straight start-goal line; max(v):
# largest speed. The paper gives no units (a DJI M300 in woods: presumably m and m/s). Its
# p-values "represent cases when the guardian is better than a human" (one-sided, test not
# named); the std columns are the table's.
PAPER_FIELD: dict[str, Any] = {
    "pilot_alone": {"max_deviation_mean": 1.03, "max_deviation_std": 0.55,
                    "max_speed_mean": 1.56, "max_speed_std": 0.52},
    "attention_gated_gaze": {"max_deviation_mean": 0.86, "max_deviation_std": 0.62,
                             "max_speed_mean": 1.10, "max_speed_std": 0.50},
    "p_max_deviation": 0.05,
    "p_max_speed": 1.57e-6,
    "source": "Yin et al., Table 'Experimental results in field test' (6 people x 16 flights from "
              "4 start points, 8 without and 8 with the guardian; a DJI M300 flown to a red chair); "
              "units not stated (presumably m and m/s); its guardian ran on f_R's saliency and on gaze",
}

FIELD_FIGURES: dict[str, str] = {
    "max_deviation": "mean",
    "max_speed": "mean",
    "success_rate": "rate",
}
"""Per-condition figures beyond the common ones, by kind, for envs that report them
(:class:`guardian_policy.envs.EnvSpec`). Names and record keys are those of
:data:`guardian_policy.training.evaluation.FIGURES`. A ``"mean"`` figure ``NAME`` gives
``NAME_mean``, ``NAME_std`` (ddof 1), ``NAME_ci`` (bootstrap) and the test ``p_NAME``
(Mann-Whitney U); a ``"rate"`` figure gives ``NAME``, ``NAME_ci``, ``NAME_count`` and
``p_NAME`` (Fisher exact)."""

PROFILE_INDEPENDENT = "-"
"""Profile of conditions that do not depend on the pilot (the guardian flying alone)."""

_REQUIRED = ("condition", "profile", "seed", "reward", "crash", "steps")
_NAN = float("nan")


# ---------------------------------------------------------------- record access


def _check_records(records: object, name: str = "records") -> list[Mapping[str, Any]]:
    """The records as a list, each checked for the keys every figure needs."""
    if isinstance(records, Mapping) or not isinstance(records, Iterable):
        raise ValueError(f"{name} must be a sequence of episode-record dicts. Got "
                         f"{type(records).__name__}.")
    out = list(records)
    for i, r in enumerate(out):
        if not isinstance(r, Mapping):
            raise ValueError(f"{name}[{i}] must be a dict (an episode record). Got "
                             f"{type(r).__name__}.")
        missing = [k for k in _REQUIRED if k not in r]
        if missing:
            raise ValueError(f"{name}[{i}] lacks key(s) {missing}; an episode record needs "
                             f"{list(_REQUIRED)}. Got keys {sorted(r)}.")
        if not isinstance(r["condition"], str) or not isinstance(r["profile"], str):
            raise ValueError(f"{name}[{i}]: condition and profile must be strings. Got "
                             f"{r['condition']!r}, {r['profile']!r}.")
        if r["crash"] and _opt_float(r.get("crash_time_s")) is None:
            raise ValueError(f"{name}[{i}] crashed but has no crash_time_s. Got "
                             f"{r.get('crash_time_s')!r}.")
    return out


def _opt_float(value: object) -> float | None:
    """``value`` as a finite float, or None when it is missing, None or nan."""
    if value is None or isinstance(value, bool):
        return None
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def record_key(record: Mapping[str, Any], *, with_d_f: bool = False) -> tuple:
    """Identity of a flight: ``(condition, profile, seed)``, plus ``d_f`` for the sweep."""
    key = (str(record["condition"]), str(record["profile"]), int(record["seed"]))
    if with_d_f:
        key += (float(record["d_f"]),)
    return key


def condition_order(names: Iterable[str]) -> list[str]:
    """Distinct ``names`` in :data:`CONDITIONS` order, unknown ones after, sorted."""
    names = set(names)
    return [c for c in CONDITIONS if c in names] + sorted(names - set(CONDITIONS))


def _canonical(records: list[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    # Sorting makes bootstrap draws independent of the order in which runs were merged.
    def key(r: Mapping[str, Any]) -> tuple:
        d_f = _opt_float(r.get("d_f"))
        return (str(r["condition"]), str(r["profile"]), int(r["seed"]),
                -math.inf if d_f is None else d_f)

    return sorted(records, key=key)


def _steps_weighted(records: Sequence[Mapping[str, Any]], field: str) -> float:
    """``sum(x * steps) / sum(steps)`` over records whose ``field`` is a number."""
    num = den = 0.0
    for r in records:
        v = _opt_float(r.get(field))
        if v is not None:
            num += v * float(r["steps"])
            den += float(r["steps"])
    return num / den if den > 0 else _NAN


def _waypoint_fraction(records: Sequence[Mapping[str, Any]]) -> float:
    fr = [float(r["caught"]) / float(r["total"]) for r in records
          if _opt_float(r.get("caught")) is not None and (_opt_float(r.get("total")) or 0) > 0]
    return float(np.mean(fr)) if fr else _NAN


def _check_boot(n_boot: object, seed: object) -> None:
    if isinstance(n_boot, bool) or not isinstance(n_boot, numbers.Integral) or n_boot < 1:
        raise ValueError(f"n_boot must be a positive integer. Got {n_boot!r}.")
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise ValueError(f"seed must be an integer. Got {seed!r}.")


# ---------------------------------------------------------------- lead time


def _lead_times(pilot_crashes: Mapping[tuple[str, int], float],
                records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Lead time of this condition's interventions before the pilot-alone crashes.

    For each pilot-alone crash at ``t_c`` on ``(profile, seed)`` whose flight this
    condition also flew (a profile-independent record ``("-", seed)`` stands for every
    profile), lead = ``t_c - max(onset <= t_c)``; a crash with no onset before it is missed.
    """
    by_key = {(str(r["profile"]), int(r["seed"])): r for r in records}
    leads: list[float] = []
    n = missed = 0
    for (profile, seed), t_c in pilot_crashes.items():
        r = by_key.get((profile, seed), by_key.get((PROFILE_INDEPENDENT, seed)))
        if r is None:
            continue
        n += 1
        onsets = [t for t in (_opt_float(x) for x in (r.get("intervention_onsets_s") or []))
                  if t is not None and t <= t_c]
        if onsets:
            leads.append(t_c - max(onsets))
        else:
            missed += 1
    return {
        "lead_time_mean": float(np.mean(leads)) if leads else _NAN,
        "lead_time_median": float(np.median(leads)) if leads else _NAN,
        "lead_time_n": n,
        "lead_time_missed": missed,
    }


# ---------------------------------------------------------------- field figures


def figure_record_key(name: str) -> str:
    """The record key a :data:`FIELD_FIGURES` figure reads (from the evaluation's FIGURES)."""
    if name not in FIELD_FIGURES:
        raise ValueError(f"figures must be among {list(FIELD_FIGURES)}. Got {name!r}.")
    keys = next(k for n, k, _ in FIGURES if n == name)
    return keys[0]


def _field_values(records: Sequence[Mapping[str, Any]], name: str) -> np.ndarray:
    """The figure's values over the records that report it: ``(n,)`` floats (rates 0/1)."""
    return _field_values_seeds(records, name)[0]


def _field_values_seeds(records: Sequence[Mapping[str, Any]], name: str) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_field_values` and the seeds of the records they come from, both ``(n,)``."""
    key = figure_record_key(name)
    if FIELD_FIGURES[name] == "rate":
        pairs = [(float(bool(r[key])), int(r["seed"])) for r in records if r.get(key) is not None]
    else:
        pairs = [(v, int(r["seed"])) for r in records if (v := _opt_float(r.get(key))) is not None]
    return np.array([v for v, _ in pairs], dtype=float), np.array([s for _, s in pairs], dtype=int)


def _field_figures(records: Sequence[Mapping[str, Any]], figures: Sequence[str], n_boot: int,
                   seed: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name in figures:
        v = _field_values(records, name)
        ci = list(bootstrap_ci(v, np.mean, n_boot=n_boot, seed=seed)) if v.size else [_NAN, _NAN]
        if FIELD_FIGURES[name] == "rate":
            out[name] = float(v.mean()) if v.size else _NAN
            out[f"{name}_ci"] = ci
            out[f"{name}_count"] = int(v.sum())
        else:
            out[f"{name}_mean"] = float(v.mean()) if v.size else _NAN
            out[f"{name}_std"] = float(v.std(ddof=1)) if v.size > 1 else (0.0 if v.size else _NAN)
            out[f"{name}_ci"] = ci
    return out


def _field_tests(records: Sequence[Mapping[str, Any]], base: Sequence[Mapping[str, Any]],
                 figures: Sequence[str], n_boot: int, seed: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name in figures:
        (x, sx), (y, sy) = _field_values_seeds(records, name), _field_values_seeds(base, name)
        if FIELD_FIGURES[name] == "rate":
            out[f"p_{name}"] = (fisher_exact_p(int(x.sum()), x.size, int(y.sum()), y.size)
                                if x.size and y.size else _NAN)
            out.update(_rate_effects(name, x, sx, y, sy, n_boot, seed))
        else:
            out[f"p_{name}"] = mann_whitney_p(x, y)
            out.update(_location_effects(name, x, sx, y, sy, n_boot, seed))
    return out


# ---------------------------------------------------------------- effect sizes


def _rate_effects(name: str, x: np.ndarray, sx: np.ndarray, y: np.ndarray, sy: np.ndarray,
                  n_boot: int, seed: int) -> dict[str, Any]:
    """``NAME_difference`` / ``NAME_ratio`` of the 0/1 samples ``x`` against ``y``, with
    seed-bootstrap intervals (seeds ``sx``, ``sy``)."""
    if not (x.size and y.size):
        return {f"{name}_difference": _NAN, f"{name}_difference_ci": [_NAN, _NAN],
                f"{name}_ratio": _NAN, f"{name}_ratio_ci": [_NAN, _NAN]}
    k1, k2 = int(x.sum()), int(y.sum())
    return {
        f"{name}_difference": risk_difference(k1, x.size, k2, y.size),
        f"{name}_difference_ci": list(cluster_bootstrap_ci(x, y, sx, sy, "difference", n_boot, seed=seed)),
        f"{name}_ratio": relative_risk(k1, x.size, k2, y.size),
        f"{name}_ratio_ci": list(cluster_bootstrap_ci(x, y, sx, sy, "ratio", n_boot, seed=seed)),
    }


def _location_effects(name: str, x: np.ndarray, sx: np.ndarray, y: np.ndarray, sy: np.ndarray,
                      n_boot: int, seed: int) -> dict[str, Any]:
    """``NAME_cliffs_delta`` (seed-bootstrap interval) and ``NAME_hl_shift`` (Moses'
    interval) of ``x`` against ``y``."""
    if not (x.size and y.size):
        return {f"{name}_cliffs_delta": _NAN, f"{name}_cliffs_delta_ci": [_NAN, _NAN],
                f"{name}_hl_shift": _NAN, f"{name}_hl_ci": [_NAN, _NAN]}
    shift, ci = hodges_lehmann_shift(x, y)
    return {
        f"{name}_cliffs_delta": cliffs_delta(x, y),
        f"{name}_cliffs_delta_ci": list(cluster_bootstrap_ci(x, y, sx, sy, "cliffs_delta", n_boot, seed=seed)),
        f"{name}_hl_shift": shift,
        f"{name}_hl_ci": list(ci),
    }


def compare(records: Sequence[Mapping[str, Any]], base: Sequence[Mapping[str, Any]], *,
            figures: Sequence[str] = (), n_boot: int = 10000, seed: int = 0) -> dict[str, Any]:
    """Tests of one condition's ``records`` against ``base``'s, each with its effect sizes.

    Args:
        records: the condition's episode records (non-empty).
        base: the baseline condition's (non-empty); paired by ``seed``.
        figures: :data:`FIELD_FIGURES` to test as well.
        n_boot: seed-bootstrap resamples of the effect intervals.
        seed: bootstrap seed.

    Returns:
        ``{"p_risk", "risk_difference", "risk_difference_ci", "relative_risk",
        "relative_risk_ci", "p_reward", "reward_cliffs_delta", "reward_cliffs_delta_ci",
        "reward_hl_shift", "reward_hl_ci"}`` plus, per figure, ``p_NAME`` and its effects
        (``NAME_difference``/``NAME_ratio`` for rates, ``NAME_cliffs_delta``/``NAME_hl_shift``
        for means, each with ``_ci``). Effects are of ``records`` minus (or over) ``base``.
    """
    crash_x = np.array([bool(r["crash"]) for r in records], dtype=float)  # (n1,)
    crash_y = np.array([bool(r["crash"]) for r in base], dtype=float)  # (n2,)
    rew_x = np.array([float(r["reward"]) for r in records])
    rew_y = np.array([float(r["reward"]) for r in base])
    sx = np.array([int(r["seed"]) for r in records])
    sy = np.array([int(r["seed"]) for r in base])
    k1, k2 = int(crash_x.sum()), int(crash_y.sum())
    risk = _rate_effects("risk", crash_x, sx, crash_y, sy, n_boot, seed)
    reward = _location_effects("reward", rew_x, sx, rew_y, sy, n_boot, seed)
    return {
        "p_risk": fisher_exact_p(k1, crash_x.size, k2, crash_y.size),
        "risk_difference": risk["risk_difference"],
        "risk_difference_ci": risk["risk_difference_ci"],
        "relative_risk": risk["risk_ratio"],
        "relative_risk_ci": risk["risk_ratio_ci"],
        "p_reward": mann_whitney_p(rew_x, rew_y),
        **reward,
        **_field_tests(records, base, figures, n_boot, seed),
    }


# ---------------------------------------------------------------- summaries


def _condition_figures(records: Sequence[Mapping[str, Any]], n_boot: int,
                       seed: int) -> dict[str, Any]:
    rewards = np.array([float(r["reward"]) for r in records])  # (n,)
    crashes = np.array([bool(r["crash"]) for r in records], dtype=float)  # (n,)
    return {
        "episodes": len(records),
        "crashes": int(crashes.sum()),
        "reward_mean": float(rewards.mean()),
        "reward_std": float(rewards.std(ddof=1)) if len(rewards) > 1 else 0.0,
        "reward_ci": list(bootstrap_ci(rewards, np.mean, n_boot=n_boot, seed=seed)),
        "risk_level": float(crashes.mean()),
        "risk_ci": list(bootstrap_ci(crashes, np.mean, n_boot=n_boot, seed=seed)),
        "waypoints_mean": _waypoint_fraction(records),
        "intervention_rate": _steps_weighted(records, "intervention_rate"),
        "guardian_share": _steps_weighted(records, "guardian_share"),
        "authority_kept": _steps_weighted(records, "authority_kept"),
    }


def summarize(records: Iterable[Mapping[str, Any]], *, n_boot: int = 10000,
              seed: int = 0, figures: Sequence[str] = (),
              paper: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Per-condition figures, tests against ``pilot_alone`` and per-profile risk.

    Args:
        records: episode records (keys in :mod:`guardian_policy.experiment.results`).
        n_boot: bootstrap resamples for every interval.
        seed: bootstrap seed.
        figures: :data:`FIELD_FIGURES` to add per condition, per profile and to the tests
            (ForestTarget: ``max_deviation``, ``max_speed``, ``success_rate``); a figure
            counts the records that report its key.
        paper: the paper's numbers returned as ``"paper"`` (default :data:`PAPER`).

    Returns:
        ``{"conditions": {name: figures}, "tests": {name: compare(name, pilot_alone)},
        "tests_vs_gaze": {control: compare(control, attention_gated_gaze)},
        "profiles": {name: {profile: {"episodes", "risk_level", "reward_mean"}}},
        "paper": paper}`` (:func:`compare` lists the tests and effects); conditions in
        :func:`condition_order`, only those present in ``records``; undefined figures are
        nan. Tests are present only when their baseline is; ``tests_vs_gaze`` holds the
        :data:`GAZE_CONTROLS` that were flown.
    """
    _check_boot(n_boot, seed)
    figures = tuple(figures)
    for name in figures:
        figure_record_key(name)  # checks the name
    recs = _canonical(_check_records(records))
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for r in recs:
        groups.setdefault(str(r["condition"]), []).append(r)
    order = condition_order(groups)

    pilot = groups.get(BASELINE, [])
    pilot_crashes = {(str(r["profile"]), int(r["seed"])): float(r["crash_time_s"])
                     for r in pilot if r["crash"]}

    conditions: dict[str, Any] = {}
    tests: dict[str, Any] = {}
    tests_vs_gaze: dict[str, Any] = {}
    profiles: dict[str, Any] = {}
    for name in order:
        g = groups[name]
        figs = _condition_figures(g, n_boot, seed)
        figs.update(_lead_times(pilot_crashes, g))
        figs.update(_field_figures(g, figures, n_boot, seed))
        conditions[name] = figs
        if pilot and name != BASELINE:
            tests[name] = compare(g, pilot, figures=figures, n_boot=n_boot, seed=seed)
        if name in GAZE_CONTROLS and GAZE_BASELINE in groups:
            tests_vs_gaze[name] = compare(g, groups[GAZE_BASELINE], figures=figures, n_boot=n_boot,
                                          seed=seed)
        by_profile: dict[str, list[Mapping[str, Any]]] = {}
        for r in g:
            by_profile.setdefault(str(r["profile"]), []).append(r)
        profiles[name] = {
            p: {"episodes": len(rs),
                "risk_level": float(np.mean([bool(r["crash"]) for r in rs])),
                "reward_mean": float(np.mean([float(r["reward"]) for r in rs])),
                **_profile_field_figures(rs, figures)}
            for p, rs in sorted(by_profile.items())
        }
    return {"conditions": conditions, "tests": tests, "tests_vs_gaze": tests_vs_gaze, "profiles": profiles,
            "paper": PAPER if paper is None else paper}


def _profile_field_figures(records: Sequence[Mapping[str, Any]], figures: Sequence[str]) -> dict[str, float]:
    out = {}
    for name in figures:
        v = _field_values(records, name)
        out[name if FIELD_FIGURES[name] == "rate" else f"{name}_mean"] = float(v.mean()) if v.size else _NAN
    return out


def sweep_summary(records: Iterable[Mapping[str, Any]], *, n_boot: int = 10000,
                  seed: int = 0) -> list[dict[str, Any]]:
    """Risk against intervention rate for each threshold ``d_f`` of the sweep.

    Args:
        records: sweep episode records, each with an extra float ``"d_f"``.
        n_boot: bootstrap resamples for ``risk_ci``.
        seed: bootstrap seed.

    Returns:
        One dict per ``(condition, d_f)``, sorted by condition (:func:`condition_order`)
        then ``d_f``: ``{"d_f", "condition", "episodes", "risk_level", "risk_ci",
        "intervention_rate", "reward_mean"}``.
    """
    _check_boot(n_boot, seed)
    recs = _check_records(records)
    for i, r in enumerate(recs):
        if _opt_float(r.get("d_f")) is None:
            raise ValueError(f"records[{i}] is not a sweep record: it needs a finite float "
                             f"'d_f'. Got {r.get('d_f')!r}.")
    groups: dict[tuple[str, float], list[Mapping[str, Any]]] = {}
    for r in _canonical(recs):
        groups.setdefault((str(r["condition"]), float(r["d_f"])), []).append(r)
    rank = {c: i for i, c in enumerate(condition_order(c for c, _ in groups))}
    out = []
    for cond, d_f in sorted(groups, key=lambda k: (rank[k[0]], k[1])):
        g = groups[(cond, d_f)]
        crashes = np.array([bool(r["crash"]) for r in g], dtype=float)
        out.append({
            "d_f": d_f,
            "condition": cond,
            "episodes": len(g),
            "risk_level": float(crashes.mean()),
            "risk_ci": list(bootstrap_ci(crashes, np.mean, n_boot=n_boot, seed=seed)),
            "intervention_rate": _steps_weighted(g, "intervention_rate"),
            "reward_mean": float(np.mean([float(r["reward"]) for r in g])),
        })
    return out


def to_jsonable(obj: Any) -> Any:
    """``obj`` with numpy scalars/arrays made Python and nan/inf floats made None.

    Dict keys become strings; tuples become lists. The result passes
    ``json.dumps(..., allow_nan=False)``.
    """
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, numbers.Integral):
        return int(obj)
    if isinstance(obj, numbers.Real):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj

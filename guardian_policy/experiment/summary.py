"""Per-condition figures of the paper experiment, computed from episode records.

:func:`summarize` turns the runner's episode records (one dict per flight; their keys are
listed in :mod:`guardian_policy.experiment.results`) into the per-condition table,
the tests against ``pilot_alone`` and the per-profile breakdown of ``results.json``;
:func:`sweep_summary` does the same for the ``d_f`` threshold sweep. :func:`to_jsonable`
turns the result into strict JSON (nan -> null).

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

from guardian_policy.experiment.stats import bootstrap_ci, fisher_exact_p, mann_whitney_p

CONDITIONS: tuple[str, ...] = (
    "pilot_alone",
    "guardian_alone",
    "attention_gated_gaze",
    "attention_gated_saliency",
    "linear_blend",
    "risk_filter",
    "random_gating",
)
"""Experimental conditions in report order; the baseline of every test is ``pilot_alone``."""

BASELINE = "pilot_alone"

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
(:mod:`guardian_policy.experiment.envs`). Names and record keys are those of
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
    from guardian_policy.training.evaluation import FIGURES

    if name not in FIELD_FIGURES:
        raise ValueError(f"figures must be among {list(FIELD_FIGURES)}. Got {name!r}.")
    keys = next(k for n, k, _ in FIGURES if n == name)
    return keys[0]


def _field_values(records: Sequence[Mapping[str, Any]], name: str) -> np.ndarray:
    """The figure's values over the records that report it: ``(n,)`` floats (rates 0/1)."""
    key = figure_record_key(name)
    if FIELD_FIGURES[name] == "rate":
        return np.array([float(bool(r[key])) for r in records if r.get(key) is not None])
    vals = [_opt_float(r.get(key)) for r in records]
    return np.array([v for v in vals if v is not None], dtype=float)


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
                 figures: Sequence[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for name in figures:
        x, y = _field_values(records, name), _field_values(base, name)
        if FIELD_FIGURES[name] == "rate":
            out[f"p_{name}"] = (fisher_exact_p(int(x.sum()), x.size, int(y.sum()), y.size)
                                if x.size and y.size else _NAN)
        else:
            out[f"p_{name}"] = mann_whitney_p(x, y)
    return out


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
        ``{"conditions": {name: figures}, "tests": {name: {"p_risk", "p_reward"}},
        "profiles": {name: {profile: {"episodes", "risk_level", "reward_mean"}}},
        "paper": paper}``; conditions in :func:`condition_order`, only those present in
        ``records``; undefined figures are nan. Tests are present only when
        ``pilot_alone`` is.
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
    profiles: dict[str, Any] = {}
    for name in order:
        g = groups[name]
        figs = _condition_figures(g, n_boot, seed)
        figs.update(_lead_times(pilot_crashes, g))
        figs.update(_field_figures(g, figures, n_boot, seed))
        conditions[name] = figs
        if pilot and name != BASELINE:
            base = conditions[BASELINE]
            tests[name] = {
                "p_risk": fisher_exact_p(figs["crashes"], figs["episodes"],
                                         base["crashes"], base["episodes"]),
                "p_reward": mann_whitney_p([float(r["reward"]) for r in g],
                                           [float(r["reward"]) for r in pilot]),
                **_field_tests(g, pilot, figures),
            }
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
    return {"conditions": conditions, "tests": tests, "profiles": profiles,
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

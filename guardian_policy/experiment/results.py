"""Write one run of the paper experiment: its jsonl records, ``results.json`` and ``results.md``.

:func:`write_results` is shared by the runner (``guardian-policy experiment``) and by
:func:`~guardian_policy.experiment.merge.merge_runs`, so a merged run and a single run
over the same flights give byte-identical files.

Episode record (one JSON object per line of ``episodes.jsonl``; one per flight)
--------------------------------------------------------------------------------

=========================  ================  =====================================================
key                        type              meaning
=========================  ================  =====================================================
``condition``              str               one of :data:`~.summary.CONDITIONS` (others allowed)
``profile``                str               simulated pilot profile; ``"-"`` when the condition
                                             does not depend on the pilot (guardian alone)
``seed``                   int               environment seed (same seed = same canyon)
``reward``                 float             episode reward (0.5 per waypoint + 0.0001 per step)
``crash``                  bool              the flight ended in a crash
``crash_time_s``           float | null      simulated time of the crash; required when crashed
``steps``                  int               control steps flown (weights the rates below)
``caught``, ``total``      int               waypoints caught / waypoints on the course
``intervention_rate``      float | null      fraction of steps with I = 1 (the guardian holds
                                             the majority of the authority)
``guardian_share``         float | null      mean guardian share of the applied control
``authority_kept``         float | null      mean ``|u - u_R|`` per action component (0 = pilot
                                             fully in control)
``intervention_onsets_s``  list[float]       times at which I switched 0 -> 1
``d_f``                    float | null      the switch's threshold (null: infinite, as in
                                             ``gaze_presence_gating``)
=========================  ================  =====================================================

Env-specific keys (:class:`guardian_policy.envs.EnvSpec`) sit between ``duration_s`` and
``intervention_rate``: CanyonRun ``distance`` (m along the centerline), ``caught``,
``total``; ForestTarget the evaluation's :data:`~guardian_policy.pilots.flight.INFO_FIELDS`:
``success`` (bool, reached the chair), ``max_deviation`` (m, the paper's max(d)),
``max_speed`` (m/s, max(v)), ``distance_to_target`` (m), ``time`` (s), ``start`` (start
point 0-3) and ``season``.

Extra keys are kept in the jsonl files and ignored by the summaries. A flight is
identified by ``(condition, profile, seed)`` (plus ``d_f`` in the sweep).

``results.json`` schema (strict JSON: undefined numbers are ``null``)
----------------------------------------------------------------------

.. code-block:: text

    {
      "schema_version": 1,
      "config":    {...},                        # the runner's configuration, as given
      "seeds":     {"first": int, "rounds": int, "values": [int, ...]},
      "bootstrap": {"n_boot": int, "seed": int, "level": 0.95},
      "conditions": {                            # CONDITIONS order, then unknown names sorted;
        NAME: {                                  # only conditions that were flown
          "episodes": int, "crashes": int,
          "reward_mean": float, "reward_std": float,      # std with ddof=1; 0 for one episode
          "reward_ci": [lo, hi],                          # bootstrap 95% CI of the mean reward
          "risk_level": float, "risk_ci": [lo, hi],       # crash fraction (paper's "risk level":
                                                          # failures within the same distance)
          "waypoints_mean": float,                        # mean of caught / total
          "guardian_share": float,                        # steps-weighted mean of the records'
          "intervention_rate": float,                     # steps-weighted mean of the records'
          "authority_kept": float,                        # steps-weighted mean of the records'
          "lead_time_mean": float, "lead_time_median": float,   # seconds, see below
          "lead_time_n": int,                             # pilot-alone crashes considered
          "lead_time_missed": int                         # ... with no onset before the crash
        }
      },
      "tests": {NAME: {                          # every condition but pilot_alone, against it
        "p_risk": float,                         # Fisher exact on crash counts
        "risk_difference": float,                # crash rate minus pilot_alone's
        "risk_difference_ci": [lo, hi],
        "relative_risk": float,                  # crash rate over pilot_alone's (inf: it had
        "relative_risk_ci": [lo, hi],            #   none; null: neither had any)
        "p_reward": float,                       # Mann-Whitney U on rewards
        "reward_cliffs_delta": float,            # P(reward > base) - P(reward < base), [-1, 1]
        "reward_cliffs_delta_ci": [lo, hi],
        "reward_hl_shift": float,                # Hodges-Lehmann: median of pairwise differences
        "reward_hl_ci": [lo, hi]                 # Moses' interval (Mann-Whitney inverted)
      }},
      "tests_vs_gaze": {CONTROL: {...}},         # summary.GAZE_CONTROLS flown (random_gating,
                                                 # gaze_presence_gating, gaze_distance_only):
                                                 # the same keys against attention_gated_gaze
      "profiles": {NAME: {PROFILE: {"episodes": int, "risk_level": float,
                                    "reward_mean": float}}},
      "paper": {...},                            # summary.PAPER: the paper's own numbers
      "sweep": [{"d_f": float, "condition": str, "episodes": int, "risk_level": float,
                 "risk_ci": [lo, hi], "intervention_rate": float, "reward_mean": float}],
      ...                                        # extra keys given to write_results
    }

Effect intervals are 95%. Risk difference, relative risk and Cliff's delta: percentile
bootstrap over seeds (:func:`~.stats.cluster_bootstrap_ci`, ``bootstrap.n_boot``
resamples): the conditions fly the same seeds with the same pilot noise, so a resampled
seed brings every flight of it, in both conditions (a ``"-"`` profile's one flight, the
others' one per profile). The Hodges-Lehmann interval is Moses' (normal approximation),
for independent samples as the Mann-Whitney test beside it. The runner's extra
``"paper_protocol"`` holds ``"conditions"``, ``"tests"`` and ``"tests_vs_gaze"`` of its
rounds; its ``"attention_analysis"`` per figure (``"mass_near_waypoint"``, ``"entropy"``,
``"stability"``) ``{"cfc", "lstm", "p_wilcoxon", "hl_shift", "hl_ci", "cliffs_delta",
"cliffs_delta_ci"}`` (:func:`~.attention_analysis.paired_effects`: the paired
Hodges-Lehmann shift CfC - LSTM with the signed-rank interval, Cliff's delta with a
bootstrap over frames).

Envs with field figures (ForestTarget; ``figures`` of :func:`write_results`) add to each
condition, per :data:`~.summary.FIELD_FIGURES` figure::

    "max_deviation_mean", "max_deviation_std", "max_deviation_ci": [lo, hi],   # m, max(d)
    "max_speed_mean", "max_speed_std", "max_speed_ci": [lo, hi],               # m/s, max(v)
    "success_rate", "success_rate_ci": [lo, hi], "success_rate_count": int     # reached the chair

(std ddof 1; intervals percentile bootstrap 95% of the mean), to each test
``"p_max_deviation"``, ``"p_max_speed"`` (Mann-Whitney U) and ``"p_success_rate"``
(Fisher exact), each with its effects (``NAME_cliffs_delta``, ``NAME_hl_shift`` for the
means; ``success_rate_difference``, ``success_rate_ratio`` for the rate; each with its
``_ci``, intervals as below), to each profile ``"max_deviation_mean"``, ``"max_speed_mean"`` and
``"success_rate"``; their ``"paper"`` is :data:`~.summary.PAPER_FIELD` (the real-drone
table: ``{condition: {"max_deviation_mean", "max_deviation_std", "max_speed_mean",
"max_speed_std"}}``, ``"p_max_deviation"``, ``"p_max_speed"``, ``"source"``). Collisions
are the common ``crashes`` / ``risk_level`` / ``p_risk``.

Lead time: for each ``(profile, seed)`` where ``pilot_alone`` crashed at ``t_c``, the same
flight of the condition is looked up (a ``"-"`` profile record stands for every profile);
lead = ``t_c`` minus the latest intervention onset ``<= t_c``. ``tests`` is empty when
``pilot_alone`` was not flown.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from guardian_policy.experiment.report import markdown_report
from guardian_policy.experiment.summary import summarize, sweep_summary, to_jsonable

SCHEMA_VERSION = 1
BOOTSTRAP_LEVEL = 0.95
RESERVED_KEYS = ("schema_version", "config", "seeds", "bootstrap", "conditions", "tests",
                 "tests_vs_gaze", "profiles", "paper", "sweep")
"""Top-level keys of ``results.json`` that ``extra`` may not override."""

EPISODES_FILE = "episodes.jsonl"
SWEEP_FILE = "sweep.jsonl"
RESULTS_FILE = "results.json"
REPORT_FILE = "results.md"


def _check_seeds(seeds: object) -> dict[str, Any]:
    if not isinstance(seeds, Mapping) or not {"first", "rounds", "values"} <= set(seeds):
        raise ValueError("seeds must be a dict {'first': int, 'rounds': int, 'values': [int]}."
                         f" Got {seeds!r}.")
    try:
        return {"first": int(seeds["first"]), "rounds": int(seeds["rounds"]),
                "values": [int(v) for v in seeds["values"]]}
    except (TypeError, ValueError) as err:
        raise ValueError(f"seeds must hold integers. Got {seeds!r}.") from err


def _write_atomic(path: Path, text: str) -> None:
    # A run killed mid-write must not leave a truncated file that a merge would read.
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _jsonl(records: Iterable[Mapping[str, Any]]) -> str:
    return "".join(json.dumps(to_jsonable(r), allow_nan=False) + "\n" for r in records)


def build_results(records: Iterable[Mapping[str, Any]],
                  sweep_records: Iterable[Mapping[str, Any]] | None,
                  config: Mapping[str, Any], seeds: Mapping[str, Any],
                  extra: Mapping[str, Any] | None = None, *, n_boot: int = 10000,
                  boot_seed: int = 0, figures: Sequence[str] = (),
                  paper: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The ``results.json`` object (already JSON-able) without writing anything.

    Arguments as :func:`write_results`.
    """
    if not isinstance(config, Mapping):
        raise ValueError(f"config must be a dict. Got {type(config).__name__}.")
    seeds = _check_seeds(seeds)
    extra = dict(extra or {})
    clash = sorted(set(extra) & set(RESERVED_KEYS))
    if clash:
        raise ValueError(f"extra must not set the reserved results.json key(s) {clash}.")
    summary = summarize(list(records), n_boot=n_boot, seed=boot_seed, figures=figures, paper=paper)
    sweep = list(sweep_records or [])
    results = {
        "schema_version": SCHEMA_VERSION,
        "config": dict(config),
        "seeds": seeds,
        "bootstrap": {"n_boot": int(n_boot), "seed": int(boot_seed), "level": BOOTSTRAP_LEVEL},
        **summary,
        "sweep": sweep_summary(sweep, n_boot=n_boot, seed=boot_seed) if sweep else [],
        **extra,
    }
    return to_jsonable(results)


def write_results(out_dir: str | os.PathLike[str], records: Iterable[Mapping[str, Any]],
                  sweep_records: Iterable[Mapping[str, Any]] | None,
                  config: Mapping[str, Any], seeds: Mapping[str, Any],
                  extra: Mapping[str, Any] | None = None, *, n_boot: int = 10000,
                  boot_seed: int = 0, figures: Sequence[str] = (),
                  paper: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Write ``episodes.jsonl``, ``sweep.jsonl``, ``results.json`` and ``results.md``.

    Args:
        out_dir: run folder; created if missing, its four files replaced.
        records: episode records (schema in this module's docstring).
        sweep_records: ``d_f`` sweep records, or None / empty for no sweep
            (``sweep.jsonl`` is then written empty).
        config: the runner's configuration (JSON-able dict), stored as given.
        seeds: ``{"first": int, "rounds": int, "values": [int, ...]}``.
        extra: further top-level keys of ``results.json`` (not the reserved ones).
        n_boot: bootstrap resamples of every interval.
        boot_seed: bootstrap seed.
        figures: :data:`~.summary.FIELD_FIGURES` to report (the env's, see
            :class:`guardian_policy.envs.EnvSpec`); none for CanyonRun.
        paper: the paper's numbers (default :data:`~.summary.PAPER`).

    Returns:
        The ``results.json`` object as written.
    """
    records = list(records)
    sweep = list(sweep_records or [])
    results = build_results(records, sweep, config, seeds, extra, n_boot=n_boot,
                            boot_seed=boot_seed, figures=figures, paper=paper)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _write_atomic(out / EPISODES_FILE, _jsonl(records))
    _write_atomic(out / SWEEP_FILE, _jsonl(sweep))
    _write_atomic(out / RESULTS_FILE, json.dumps(results, indent=2, allow_nan=False) + "\n")
    _write_atomic(out / REPORT_FILE, markdown_report(results))
    return results

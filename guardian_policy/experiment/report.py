"""``results.md``: the paper-experiment results as Markdown tables.

:func:`markdown_report` renders a ``results.json`` object (schema in
:mod:`guardian_policy.experiment.results`): the condition table with the paper's two rows
beside it (every p-value with its effect size and interval), the gating controls against
``attention_gated_gaze``, risk per pilot profile, the ``d_f`` sweep when there is one, and
a legend. Runs
with field figures get a table of them per condition with their p-values: ForestTarget's
max(d), max(v), success and collisions beside the paper's field numbers, a user's env's
success and collisions (``EnvSpec.figures``). An env that names no paper table
(``EnvSpec.paper``) gets no paper rows and a legend of its own.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from guardian_policy.experiment.summary import FIELD_FIGURES, GAZE_BASELINE, PAPER, condition_order

_DASH = "–"


def _num(v: object, fmt: str = ".3f") -> str:
    """``v`` formatted, or a dash when it is missing / null / nan."""
    if v is None or isinstance(v, bool):
        return _DASH
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return _DASH
    return format(f, fmt) if math.isfinite(f) else _DASH


def _finite(v: object) -> bool:
    """Whether ``v`` is a number that prints (not missing, null or nan)."""
    return _num(v) != _DASH


def _pct(v: object) -> str:
    return _num(v, ".1%")


def _p(v: object) -> str:
    """p-value: 3 significant digits, scientific notation below 1e-4."""
    s = _num(v, ".3g")
    if s == _DASH:
        return s
    return format(float(v), ".1e") if float(v) < 1e-4 else s  # type: ignore[arg-type]


def _ci(ci: object, fmt: str = ".1%") -> str:
    if not isinstance(ci, Sequence) or len(ci) != 2:
        return ""
    lo, hi = (_num(c, fmt) for c in ci)
    return "" if _DASH in (lo, hi) else f" [{lo}, {hi}]"


def _signed(v: object, fmt: str) -> str:
    """``_num`` with a sign in ``fmt``, but none on a zero (``-0.000`` from rounding)."""
    s = _num(v, fmt)
    return s[1:] if s[:1] in "+-" and not s.strip("+-0.%") else s


def _eff(t: Mapping[str, Any], key: str, fmt: str, ci_key: str | None = None) -> str:
    """Effect ``t[key]`` with its interval ``t[key + "_ci"]`` (or ``t[ci_key]``)."""
    ci = t.get(ci_key or key + "_ci")
    if not isinstance(ci, Sequence) or len(ci) != 2 or _DASH in (_num(ci[0]), _num(ci[1])):
        return _signed(t.get(key), fmt)
    return f"{_signed(t.get(key), fmt)} [{_signed(ci[0], fmt)}, {_signed(ci[1], fmt)}]"


_RISK_HEADER = ["p_risk", "risk diff [95% CI]", "relative risk [95% CI]", "p_reward",
                "Cliff's δ reward [95% CI]", "HL shift reward [95% CI]"]


def _test_cells(t: Mapping[str, Any]) -> list[str]:
    """The crash and reward tests of one comparison, each followed by its effect sizes."""
    return [_p(t.get("p_risk")), _eff(t, "risk_difference", "+.1%"), _eff(t, "relative_risk", ".2f"),
            _p(t.get("p_reward")), _eff(t, "reward_cliffs_delta", "+.2f"),
            _eff(t, "reward_hl_shift", "+.3f", "reward_hl_ci")]


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    return [_row(header), _row(["---"] * len(header)), *(_row(r) for r in rows)]


def _condition_table(results: Mapping[str, Any]) -> list[str]:
    conds = results.get("conditions") or {}
    tests = results.get("tests") or {}
    paper = _paper(results)
    # the waypoints column only for envs with waypoints (CanyonRun's courses)
    waypoints = any(_finite(c.get("waypoints_mean")) for c in conds.values())
    header = ["condition", "episodes", "reward (mean ± std)", "risk level [95% CI]",
              *(["waypoints"] if waypoints else []), "intervention rate", "guardian share", "authority kept",
              "lead time median (s)", *_RISK_HEADER]
    rows = []
    for name in condition_order(conds):
        c, t = conds[name], tests.get(name, {})
        lead = _num(c.get("lead_time_median"), ".2f")
        if c.get("lead_time_n"):
            lead += f" ({c.get('lead_time_missed', 0)}/{c['lead_time_n']} missed)"
        rows.append([
            f"`{name}`", str(c.get("episodes", _DASH)),
            f"{_num(c.get('reward_mean'))} ± {_num(c.get('reward_std'))}",
            _pct(c.get("risk_level")) + _ci(c.get("risk_ci")),
            *([_pct(c.get("waypoints_mean"))] if waypoints else []), _pct(c.get("intervention_rate")),
            _pct(c.get("guardian_share")), _num(c.get("authority_kept")), lead, *_test_cells(t),
        ])
    for label, key, p_risk in (("paper: human", "pilot_alone", None),
                               ("paper: with guardian", "attention_gated_gaze",
                                paper.get("p_risk"))):
        ref = paper.get(key) or {}
        if "reward_mean" not in ref:
            continue  # the paper's numbers are another table's (the field test)
        rows.append([label, _DASH,
                     f"{_num(ref.get('reward_mean'), '.2f')} ± {_num(ref.get('reward_std'), '.2f')}",
                     _pct(ref.get("risk_level")), *([_DASH] if waypoints else []), _DASH, _DASH, _DASH, _DASH,
                     _p(p_risk), *[_DASH] * (len(_RISK_HEADER) - 1)])
    return _table(header, rows)


def _controls_table(results: Mapping[str, Any]) -> list[str]:
    """The gating controls tested against the paper's switch (``tests_vs_gaze``)."""
    conds = results.get("conditions") or {}
    tests = results.get("tests_vs_gaze") or {}
    rows = []
    for name in condition_order(tests):
        c = conds.get(name) or {}
        rows.append([f"`{name}`", str(c.get("episodes", _DASH)), _pct(c.get("risk_level")),
                     _pct(c.get("intervention_rate")), *_test_cells(tests[name])])
    return _table(["condition", "episodes", "risk level", "intervention rate", *_RISK_HEADER], rows)


def _paper(results: Mapping[str, Any]) -> Mapping[str, Any]:
    """The paper's numbers of the run: its ``"paper"`` (empty for an env that names no paper
    table), :data:`~.summary.PAPER` for results written before runs carried one."""
    paper = results.get("paper")
    return PAPER if paper is None else paper


def _is_field_paper(paper: Mapping[str, Any]) -> bool:
    """Whether ``paper`` is the paper's real-drone table (max(d), max(v): ForestTarget)."""
    return "max_deviation_mean" in (paper.get("pilot_alone") or {})


def field_figures(results: Mapping[str, Any]) -> list[str]:
    """The :data:`~.summary.FIELD_FIGURES` the run's conditions hold, in that table's order."""
    conds = results.get("conditions") or {}
    return [n for n in FIELD_FIGURES if any(f"{n}_mean" in c or n in c for c in conds.values())]


def _mean_std_ci(c: Mapping[str, Any], name: str) -> str:
    return (f"{_num(c.get(name + '_mean'), '.2f')} ± {_num(c.get(name + '_std'), '.2f')}"
            f"{_ci(c.get(name + '_ci'), '.2f')}")


#: how the field table names each figure
_FIELD_LABELS = {"max_deviation": "max(d) m", "max_speed": "max(v) m/s", "success_rate": "success"}


def _field_columns(name: str) -> tuple[list[str], list[str]]:
    """(the figure's own columns, its test columns) of the field table."""
    label = _FIELD_LABELS.get(name, name)
    if FIELD_FIGURES[name] == "rate":
        return [f"{label} [95% CI]"], [f"p {label}", f"{label} diff [95% CI]"]
    return [f"{label}: mean ± std [95% CI]"], [f"p {label}", f"Cliff's δ {label} [95% CI]"]


def _field_cells(name: str, c: Mapping[str, Any], t: Mapping[str, Any]) -> tuple[list[str], list[str]]:
    if FIELD_FIGURES[name] == "rate":
        return ([_pct(c.get(name)) + _ci(c.get(f"{name}_ci"))],
                [_p(t.get(f"p_{name}")), _eff(t, f"{name}_difference", "+.1%")])
    return [_mean_std_ci(c, name)], [_p(t.get(f"p_{name}")), _eff(t, f"{name}_cliffs_delta", "+.2f")]


def _field_paper_cells(name: str, ref: Mapping[str, Any], paper: Mapping[str, Any],
                       with_p: bool) -> tuple[list[str], list[str]]:
    if FIELD_FIGURES[name] == "rate" or f"{name}_mean" not in ref:
        return [_DASH], [_DASH, _DASH]
    return ([f"{_num(ref.get(f'{name}_mean'), '.2f')} ± {_num(ref.get(f'{name}_std'), '.2f')}"],
            [_p(paper.get(f"p_{name}")) if with_p else _DASH, _DASH])


def _field_table(results: Mapping[str, Any]) -> list[str]:
    """Per condition: the env's field figures, collisions and intervention rate, each figure's
    test against ``pilot_alone``; the paper's field rows where the run has them."""
    conds = results.get("conditions") or {}
    tests = results.get("tests") or {}
    paper = _paper(results)
    figures = field_figures(results)
    columns = [_field_columns(n) for n in figures]
    own = [h for a, _ in columns for h in a]
    tested = [h for _, b in columns for h in b]
    header = ["condition", "episodes", *own, "collisions [95% CI]", "intervention rate", *tested,
              "p collisions", "risk diff [95% CI]"]
    rows = []
    for name in condition_order(conds):
        c, t = conds[name], tests.get(name, {})
        cells = [_field_cells(n, c, t) for n in figures]
        rows.append([f"`{name}`", str(c.get("episodes", _DASH)), *[x for a, _ in cells for x in a],
                     _pct(c.get("risk_level")) + _ci(c.get("risk_ci")), _pct(c.get("intervention_rate")),
                     *[x for _, b in cells for x in b], _p(t.get("p_risk")), _eff(t, "risk_difference", "+.1%")])
    for label, key, with_p in (("paper: human", "pilot_alone", False),
                               ("paper: with guardian", "attention_gated_gaze", True)):
        ref = paper.get(key) or {}
        if not _is_field_paper(paper) or not ref:
            continue
        cells = [_field_paper_cells(n, ref, paper, with_p) for n in figures]
        rows.append([label, "48", *[x for a, _ in cells for x in a], _DASH, _DASH,
                     *[x for _, b in cells for x in b], _DASH, _DASH])
    return _table(header, rows)


def _field_cell(e: Mapping[str, Any], figures: Sequence[str]) -> str:
    return " / ".join(_pct(e.get(n)) if FIELD_FIGURES[n] == "rate" else _num(e.get(f"{n}_mean"), ".2f")
                      for n in figures)


def _risk_cell(e: Mapping[str, Any]) -> str:
    return f"{_pct(e['risk_level'])} (n={e['episodes']})"


def _profile_table(results: Mapping[str, Any], cell=_risk_cell, title: str = "profile") -> list[str]:
    """One row per pilot profile, one column per condition, ``cell`` of each entry."""
    prof = results.get("profiles") or {}
    names = condition_order(prof)
    profiles = sorted({p for n in names for p in prof[n]})
    rows = []
    for p in profiles:
        cells = [f"`{p}`"]
        for n in names:
            e = prof[n].get(p)
            cells.append(cell(e) if e else _DASH)
        rows.append(cells)
    return _table([title, *(f"`{n}`" for n in names)], rows)


def _sweep_table(sweep: Sequence[Mapping[str, Any]]) -> list[str]:
    rows = [[_num(s.get("d_f"), ".3g"), f"`{s.get('condition', _DASH)}`",
             str(s.get("episodes", _DASH)), _pct(s.get("risk_level")) + _ci(s.get("risk_ci")),
             _pct(s.get("intervention_rate")), _num(s.get("reward_mean"))] for s in sweep]
    return _table(["d_f", "condition", "episodes", "risk level [95% CI]",
                   "intervention rate", "reward mean"], rows)


_AUTHORITY_TERMS = """\
- **intervention rate**: fraction of control steps on which the guardian holds the
  majority of the authority (for the hard switch: I = 1), steps-weighted over flights.
- **guardian share**: steps-weighted mean of the guardian's share of the applied control,
  ``I Q_G / (Q_h + I Q_G)`` (a linear blend holds ``alpha`` at every step).
- **authority kept**: steps-weighted mean |u − u_R| per action component, the distance
  between applied and pilot control; lower = more pilot authority.
- **lead time median**: over the flights where the pilot alone crashed at t_c, the median
  of t_c minus the latest intervention onset at or before t_c in the same flight
  (profile, seed) of this condition; "missed" counts crashes with no onset before them.
"""
"""The legend's terms of who flies, shared by every env's legend."""


_LEGEND = """\
- **episodes**: flights of the condition (profiles x seeds; the guardian alone flies each
  seed once, profile `-`).
- **reward**: mean ± std (ddof = 1) of the episode reward (0.5 per waypoint caught +
  0.0001 per step). The paper's reward scale differs from CanyonRun's: compare the
  direction of the change, not the numbers.
- **risk level**: fraction of flights that crashed. Every flight has the same length, so
  this is the paper's failure rate within the same flying distance. Bracket: percentile
  bootstrap 95% interval.
- **waypoints**: mean fraction of the course's waypoints caught.
""" + _AUTHORITY_TERMS + """\
- **p_risk**: two-sided Fisher exact test of the crash counts against `pilot_alone`.
  **risk diff**: the condition's crash rate minus the baseline's (percentage points);
  **relative risk**: their ratio.
- **p_reward**: two-sided Mann-Whitney U test of the rewards against `pilot_alone`.
  **Cliff's δ**: P(reward > baseline's) − P(reward < baseline's) over all pairs of flights
  (the Mann-Whitney test's effect, in [−1, 1]); **HL shift**: Hodges-Lehmann, the median of
  all pairwise reward differences (reward units).
- **Effect intervals**: 95%. Risk difference, relative risk and Cliff's δ: percentile
  bootstrap over seeds; paired flights share a seed's canyon and pilot noise, so a resampled
  seed brings every flight of it in both conditions. HL shift: Moses' interval (the
  Mann-Whitney test inverted; independent samples, as the test assumes).
- **Controls against `attention_gated_gaze`**: the same tests and effects with the paper's
  switch as the baseline. `random_gating` intervenes at its rate at random times;
  `gaze_presence_gating` only when the gaze is missing or off the image longer than
  `max_stale_s` (the switch with d_f = ∞); `gaze_distance_only` only when the attention
  centers are farther apart than d_f (stale gaze holds the last decision).
- **paper rows**: Yin et al., simulation table (6 people x 10 rounds); the human std 0.38
  and the with-guardian std 0.47 are the table's two std columns.
"""


_ENV_LEGEND = """\
- **episodes**: flights of the condition (profiles x seeds; the guardian alone flies each
  seed once, profile `-`). Every condition flies the same seeds with the same pilot noise
  (paired flights).
- **reward**: mean ± std (ddof = 1) of the env's episode reward.
- **risk level** / **collisions**: fraction of flights that ended in a crash (the env's
  ``info["crash"]``); **success**: fraction of flights the env reports successful
  (``info["success"]``). Brackets: percentile bootstrap 95% intervals.
""" + _AUTHORITY_TERMS + """\
- **p_risk**, **p collisions**, **p success**: two-sided Fisher exact tests of the counts
  against `pilot_alone`, with the difference of the rates (percentage points); **relative
  risk**: the ratio of the crash rates. **p_reward**: two-sided Mann-Whitney U with
  Cliff's δ and the Hodges-Lehmann shift. Effect intervals: percentile bootstrap over
  seeds (a resampled seed brings every flight of it in both conditions), Moses' interval
  for the HL shift.
- No paper table: the env names none (``EnvSpec.paper``).
"""


_FIELD_LEGEND = """\
- **The real-drone protocol in simulation** (ForestTarget): each pilot profile flies the same
  seeds (forests) in every condition; seed k starts from start point k mod 4 in season
  (k + k // 4) mod 3 (spring, autumn, winter), so 8 flights per condition fly every start
  twice. The paper: 6 people x 16 flights, 8 alone and 8 with the guardian.
- **max(d)**: the largest horizontal distance (m) of the flown trace from the straight line
  start -> chair (ForestTarget's ``info["max_deviation"]``), over the whole flight, crashed
  or not; **max(v)**: the largest speed (m/s). Mean ± std (ddof = 1) [percentile bootstrap
  95% interval of the mean].
- **success**: reached the chair (within 2 m); **collisions**: the flight ended in a crash
  (tree, ground, ceiling, bounds); brackets: bootstrap 95% intervals.
- **intervention rate**: fraction of control steps on which the guardian holds the majority
  of the authority (for the hard switch: I = 1), steps-weighted over flights.
- **p max(d)**, **p max(v)**: two-sided Mann-Whitney U against `pilot_alone`, each with
  Cliff's δ (P(larger than pilot_alone's) − P(smaller)); **p success**, **p collisions**:
  two-sided Fisher exact against `pilot_alone`, each with the difference of the rates
  (percentage points). Intervals: percentile bootstrap 95% over seeds (paired flights: a
  resampled seed brings every flight of it in both conditions). `results.json` also holds
  the relative risks and Hodges-Lehmann shifts.
- **gaze_presence_gating** / **gaze_distance_only**: the gaze switch with one trigger only
  (gaze missing beyond `max_stale_s`; the attention distance); tested against
  `attention_gated_gaze` too in the Controls table.
- **paper rows**: Yin et al., "Experimental results in field test" (6 people x 8 flights per
  condition, 48 each; units not stated, presumably m and m/s). Its p-values are for "the
  guardian is better than a human" (one-sided; the test is not named). The paper's guardian
  ran on a real M300 with RGB in the woods; compare the direction of the change.
- **reward** (Conditions table): ForestTarget's +1 per metre closed toward the chair, +10 on
  success, -10 on a crash. **waypoints**: none in this env. **authority kept**, **guardian
  share**, **lead time**: as defined for the canyon experiment (the guardian share is
  ``I Q_G / (Q_h + I Q_G)`` of the model-free cooperative QP).
"""


def _tuning_table(tuning: Mapping[str, Any]) -> list[str]:
    rows = []
    for condition, grid in tuning["grids"].items():
        for r in grid["rows"]:
            mark = " **(chosen)**" if r["value"] == grid["chosen"] else ""
            rows.append([f"`{condition}`", f"{grid['parameter']} = {_num(r['value'], 'g')}{mark}",
                         str(r["episodes"]), _pct(r["risk_level"]), _pct(r["guardian_share"]),
                         _num(r["objective"])])
    seeds = tuning.get("seeds") or []
    head = [f"Seeds {min(seeds)}..{max(seeds)}; objective = risk + {tuning.get('intervention_cost')} x "
            "guardian share (lowest wins).", ""] if seeds else []
    return head + _table(["condition", "value", "episodes", "risk", "guardian share", "objective"], rows)


def _analysis_table(a: Mapping[str, Any]) -> list[str]:
    rows = []
    for metric, label in (("mass_near_waypoint", "saliency mass near the waypoint"),
                          ("entropy", "saliency entropy (normalized)"),
                          ("stability", "stability under noise (SSIM)")):
        m = a.get(metric) or {}
        cells = [label]
        for model in ("cfc", "lstm"):
            f = m.get(model) or {}
            cells.append(f"{_num(f.get('mean'))} {_ci(f.get('ci'), '.3f')}")
        cells += [_p(m.get("p_wilcoxon")), _eff(m, "hl_shift", "+.4f", "hl_ci"),
                  _eff(m, "cliffs_delta", "+.3f")]
        rows.append(cells)
    head = [f"{a.get('frames')} frames with a waypoint in view from the expert's flights on seeds "
            f"{a.get('seeds')}; mass within {a.get('radius_px')} px; noise std {a.get('noise_std')}; "
            "paired Wilcoxon signed-rank test; HL shift: Hodges-Lehmann estimate of the paired "
            "differences CfC − LSTM (median of their Walsh averages) with the signed-rank test's "
            "95% interval; Cliff's δ: P(CfC > LSTM) − P(CfC < LSTM) over all pairs of frames, "
            "95% percentile bootstrap over frames (both models' values of a frame together).", ""]
    return head + _table(["figure", "CfC", "LSTM", "p", "HL shift [95% CI]", "Cliff's δ [95% CI]"], rows)


def markdown_report(results: Mapping[str, Any]) -> str:
    """Markdown tables of a ``results.json`` object.

    Args:
        results: the dict :func:`~guardian_policy.experiment.results.write_results`
            returns (or ``json.load`` of its ``results.json``).

    Returns:
        The Markdown text, ending with a newline.
    """
    if not isinstance(results, Mapping) or "conditions" not in results:
        raise ValueError("results must be a results.json dict with a 'conditions' key. Got "
                         f"{type(results).__name__}"
                         f"{' with keys ' + str(sorted(results)) if isinstance(results, Mapping) else ''}.")
    lines = ["# Paper experiment: results", ""]
    seeds = results.get("seeds") or {}
    if seeds.get("values"):
        vals = seeds["values"]
        lines += [f"Seeds: {len(vals)} ({min(vals)}..{max(vals)}).", ""]
    boot = results.get("bootstrap") or {}
    if boot:
        lines += [f"Bootstrap: {boot.get('n_boot')} resamples, seed {boot.get('seed')}.", ""]
    figures = field_figures(results)
    field_paper = _is_field_paper(_paper(results))
    labels = ", ".join([*(_FIELD_LABELS.get(n, n) for n in figures), "collisions"])
    if figures:
        lines += [f"## The paper's real-drone table: {labels}" if field_paper else f"## Per condition: {labels}",
                  "", *_field_table(results), ""]
    lines += ["## Conditions", "", *_condition_table(results), ""]
    if results.get("tests_vs_gaze"):
        lines += [f"## Controls against `{GAZE_BASELINE}`", "", *_controls_table(results), ""]
    if results.get("profiles"):
        lines += ["## Risk level per pilot profile", "", *_profile_table(results), ""]
        if figures:
            names = [_FIELD_LABELS.get(n, n) for n in figures]
            lines += [f"## {', '.join(names)} per pilot profile", "",
                      *_profile_table(results, lambda e: _field_cell(e, figures),
                                      "profile: " + " / ".join(names)), ""]
    paper = results.get("paper_protocol") or {}
    if paper.get("conditions"):
        lines += [f"## The paper's protocol: the first {paper.get('rounds')} rounds of each profile", "",
                  *(_field_table({**paper, "paper": _paper(results)}) if figures else
                    _condition_table({**paper, "paper": _paper(results)})), ""]
    if results.get("sweep"):
        lines += ["## Threshold sweep (d_f)", "", *_sweep_table(results["sweep"]), ""]
    if isinstance(results.get("tuning"), Mapping) and results["tuning"].get("grids"):
        lines += ["## Thresholds chosen on the tuning seeds", "", *_tuning_table(results["tuning"]), ""]
    if results.get("attention_analysis"):
        lines += ["## Attention analysis: CfC against LSTM", "", *_analysis_table(results["attention_analysis"]), ""]
    legend = _FIELD_LEGEND if field_paper else _LEGEND if _paper(results) else _ENV_LEGEND
    lines += ["## Legend", "", legend]
    return "\n".join(lines).rstrip("\n") + "\n"

"""``results.md``: the paper-experiment results as Markdown tables.

:func:`markdown_report` renders a ``results.json`` object (schema in
:mod:`guardian_policy.experiment.results`): the condition table with the paper's two rows
beside it, risk per pilot profile, the ``d_f`` sweep when there is one, and a legend.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from guardian_policy.experiment.summary import PAPER, condition_order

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


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    return [_row(header), _row(["---"] * len(header)), *(_row(r) for r in rows)]


def _condition_table(results: Mapping[str, Any]) -> list[str]:
    conds = results.get("conditions") or {}
    tests = results.get("tests") or {}
    paper = results.get("paper") or PAPER
    header = ["condition", "episodes", "reward (mean ± std)", "risk level [95% CI]",
              "waypoints", "intervention rate", "guardian share", "authority kept", "lead time median (s)",
              "p_risk", "p_reward"]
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
            _pct(c.get("waypoints_mean")), _pct(c.get("intervention_rate")),
            _pct(c.get("guardian_share")), _num(c.get("authority_kept")), lead, _p(t.get("p_risk")), _p(t.get("p_reward")),
        ])
    for label, key, p_risk in (("paper: human", "pilot_alone", None),
                               ("paper: with guardian", "attention_gated_gaze",
                                paper.get("p_risk"))):
        ref = paper.get(key) or {}
        rows.append([label, _DASH,
                     f"{_num(ref.get('reward_mean'), '.2f')} ± {_num(ref.get('reward_std'), '.2f')}",
                     _pct(ref.get("risk_level")), _DASH, _DASH, _DASH, _DASH, _DASH, _p(p_risk), _DASH])
    return _table(header, rows)


def _profile_table(results: Mapping[str, Any]) -> list[str]:
    prof = results.get("profiles") or {}
    names = condition_order(prof)
    profiles = sorted({p for n in names for p in prof[n]})
    rows = []
    for p in profiles:
        cells = [f"`{p}`"]
        for n in names:
            e = prof[n].get(p)
            cells.append(f"{_pct(e['risk_level'])} (n={e['episodes']})" if e else _DASH)
        rows.append(cells)
    return _table(["profile", *(f"`{n}`" for n in names)], rows)


def _sweep_table(sweep: Sequence[Mapping[str, Any]]) -> list[str]:
    rows = [[_num(s.get("d_f"), ".3g"), f"`{s.get('condition', _DASH)}`",
             str(s.get("episodes", _DASH)), _pct(s.get("risk_level")) + _ci(s.get("risk_ci")),
             _pct(s.get("intervention_rate")), _num(s.get("reward_mean"))] for s in sweep]
    return _table(["d_f", "condition", "episodes", "risk level [95% CI]",
                   "intervention rate", "reward mean"], rows)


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
- **intervention rate**: fraction of control steps on which the guardian holds the
  majority of the authority (for the hard switch: I = 1), steps-weighted over flights.
- **guardian share**: steps-weighted mean of the guardian's share of the applied control,
  ``I Q_G / (Q_h + I Q_G)`` (a linear blend holds ``alpha`` at every step).
- **authority kept**: steps-weighted mean |u − u_R| per action component, the distance
  between applied and pilot control; lower = more pilot authority.
- **lead time median**: over the flights where the pilot alone crashed at t_c, the median
  of t_c minus the latest intervention onset at or before t_c in the same flight
  (profile, seed) of this condition; "missed" counts crashes with no onset before them.
- **p_risk**: two-sided Fisher exact test of the crash counts against `pilot_alone`.
- **p_reward**: two-sided Mann-Whitney U test of the rewards against `pilot_alone`.
- **paper rows**: Yin et al., simulation table (6 people x 10 rounds); the human std 0.38
  and the with-guardian std 0.47 are the table's two std columns.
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
        cells.append(_p(m.get("p_wilcoxon")))
        rows.append(cells)
    head = [f"{a.get('frames')} frames with a waypoint in view from the expert's flights on seeds "
            f"{a.get('seeds')}; mass within {a.get('radius_px')} px; noise std {a.get('noise_std')}; "
            "paired Wilcoxon signed-rank test.", ""]
    return head + _table(["figure", "CfC", "LSTM", "p"], rows)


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
    lines += ["## Conditions", "", *_condition_table(results), ""]
    if results.get("profiles"):
        lines += ["## Risk level per pilot profile", "", *_profile_table(results), ""]
    paper = results.get("paper_protocol") or {}
    if paper.get("conditions"):
        lines += [f"## The paper's protocol: the first {paper.get('rounds')} rounds of each profile", "",
                  *_condition_table({**paper, "paper": results.get("paper")}), ""]
    if results.get("sweep"):
        lines += ["## Threshold sweep (d_f)", "", *_sweep_table(results["sweep"]), ""]
    if isinstance(results.get("tuning"), Mapping) and results["tuning"].get("grids"):
        lines += ["## Thresholds chosen on the tuning seeds", "", *_tuning_table(results["tuning"]), ""]
    if results.get("attention_analysis"):
        lines += ["## Attention analysis: CfC against LSTM", "", *_analysis_table(results["attention_analysis"]), ""]
    lines += ["## Legend", "", _LEGEND]
    return "\n".join(lines).rstrip("\n") + "\n"

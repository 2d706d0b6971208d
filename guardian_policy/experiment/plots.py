"""Figures of the paper experiment (matplotlib, headless).

- :func:`plot_conditions`: risk level and reward per condition, the paper's values beside.
- :func:`plot_field_figures`: max(d), max(v), success and collisions per condition, the
  paper's real-drone table beside (envs with field figures: ForestTarget).
- :func:`plot_tradeoff`: crash rate against intervention rate over the ``d_f`` sweep.
- :func:`plot_timeline`: one flight: attention distance, I(t), pilot vs applied control.
- :func:`plot_saliency_pairs`: observations with CfC and LSTM saliency, as the paper's figure.

Every function writes a PNG and returns its path. Figures are built on
:class:`matplotlib.figure.Figure` directly and saved through the Agg canvas, never
through pyplot: no display is needed and the process-wide backend is left alone (an
interactive app importing this package keeps its own).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from guardian_policy.experiment.report import field_figures
from guardian_policy.experiment.summary import PAPER, condition_order

_EVENT_STYLE = {"waypoint": ("tab:green", ":"), "crash": ("tab:red", "-"),
                "fallback": ("tab:purple", "--"), "success": ("tab:green", "-")}
_DPI = 120


def _f(v: object) -> float:
    """``v`` as float, nan for None (results.json writes nan as null)."""
    return float("nan") if v is None else float(v)  # type: ignore[arg-type]


def _figure(figsize: tuple[float, float]) -> Figure:
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)  # attaches itself as fig.canvas: PNG output without pyplot
    return fig


def _save(fig: Figure, path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=_DPI, bbox_inches="tight")
    return p


def _ci_err(center: np.ndarray, ci: list[Sequence[object] | None]) -> np.ndarray:
    """Asymmetric error bars ``(2, n)`` from intervals; 0 where an interval is missing."""
    lo = np.array([_f(c[0]) if c else np.nan for c in ci])
    hi = np.array([_f(c[1]) if c else np.nan for c in ci])
    err = np.stack([center - lo, hi - center])
    return np.nan_to_num(np.clip(err, 0.0, None))


def plot_conditions(results: Mapping[str, Any], path: str | os.PathLike[str]) -> Path:
    """Bar charts of risk level (with its 95% CI) and reward (mean ± std) per condition.

    The paper's human and with-guardian values are drawn as markers on the
    ``pilot_alone`` and ``attention_gated_gaze`` bars (their reward scale differs).

    Args:
        results: a ``results.json`` object.
        path: PNG to write.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    conds = results.get("conditions") if isinstance(results, Mapping) else None
    if not conds:
        raise ValueError("results must be a results.json dict with a non-empty 'conditions'.")
    paper = results.get("paper") or PAPER
    names = condition_order(conds)
    x = np.arange(len(names))
    risk = np.array([_f(conds[n]["risk_level"]) for n in names])
    reward = np.array([_f(conds[n]["reward_mean"]) for n in names])
    std = np.nan_to_num(np.array([_f(conds[n].get("reward_std")) for n in names]))

    fig = _figure((max(8.0, 1.6 * len(names)), 4.0))
    ax_r, ax_w = fig.subplots(1, 2)
    ax_r.bar(x, risk, color="tab:red", alpha=0.7,
             yerr=_ci_err(risk, [conds[n].get("risk_ci") for n in names]), capsize=4)
    ax_r.set_ylabel("risk level (crash fraction)")
    ax_r.set_ylim(0.0, 1.0)
    ax_w.bar(x, reward, color="tab:blue", alpha=0.7, yerr=std, capsize=4)
    ax_w.set_ylabel("reward (mean ± std)")
    for label, key, marker in (("paper: human", "pilot_alone", "o"),
                               ("paper: with guardian", "attention_gated_gaze", "D")):
        if key in names and "risk_level" in (paper.get(key) or {}):
            i = names.index(key)
            ax_r.plot(i, paper[key]["risk_level"], marker, color="k", label=label)
            ax_w.errorbar(i, paper[key]["reward_mean"], yerr=paper[key]["reward_std"],
                          fmt=marker, color="k", capsize=3, label=label)
    for ax in (ax_r, ax_w):
        ax.set_xticks(x, names, rotation=30, ha="right")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize="small")
    ax_r.set_title("risk level, 95% bootstrap CI")
    ax_w.set_title("reward (paper's scale differs)")
    fig.tight_layout()
    return _save(fig, path)


def has_field_figures(results: Mapping[str, Any]) -> bool:
    """Whether ``results`` holds field figures (max(d), max(v), success) of an env that
    reports them (:func:`~guardian_policy.experiment.report.field_figures`)."""
    return bool(field_figures(results))


#: field figure -> its panel: (value key, interval key, title, colour)
_FIELD_PANELS = {"max_deviation": ("max_deviation_mean", "max_deviation_ci", "max(d) (m)", "tab:blue"),
                 "max_speed": ("max_speed_mean", "max_speed_ci", "max(v) (m/s)", "tab:purple"),
                 "success_rate": ("success_rate", "success_rate_ci", "success rate", "tab:green")}


def plot_field_figures(results: Mapping[str, Any], path: str | os.PathLike[str]) -> Path:
    """The paper's real-drone figures per condition: max(d) and max(v) (mean, 95% CI),
    success and collision rates (95% CI); the paper's means (± std) as black markers on
    ``pilot_alone`` and ``attention_gated_gaze``.

    Args:
        results: a ``results.json`` object with field figures (:func:`has_field_figures`).
        path: PNG to write.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    conds = results.get("conditions") if isinstance(results, Mapping) else None
    if not conds or not has_field_figures(results):
        raise ValueError("results must be a results.json dict whose conditions hold field figures "
                         "(max_deviation_mean, max_speed_mean, success_rate).")
    paper = results.get("paper") or {}
    names = condition_order(conds)
    x = np.arange(len(names))
    # a panel for each field figure the run holds (a user's env may report success only)
    panels = [_FIELD_PANELS[n] for n in field_figures(results)]
    panels.append(("risk_level", "risk_ci", "collision rate", "tab:red"))
    fig = _figure((max(2.5 * len(panels), 0.6 * len(panels) * len(names)), 4.0))
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    for ax, (key, ci_key, label, color) in zip(axes, panels, strict=True):
        v = np.array([_f(conds[n].get(key)) for n in names])
        ax.bar(x, v, color=color, alpha=0.7, yerr=_ci_err(v, [conds[n].get(ci_key) for n in names]),
               capsize=4)
        ax.set_title(label)
        if key in ("success_rate", "risk_level"):
            ax.set_ylim(0.0, 1.0)
        std_key = key.replace("_mean", "_std")
        for plabel, cond, marker in (("paper: human", "pilot_alone", "o"),
                                     ("paper: with guardian", "attention_gated_gaze", "D")):
            ref = paper.get(cond) if isinstance(paper.get(cond), Mapping) else {}
            if cond in names and key in ref:
                ax.errorbar(names.index(cond), ref[key], yerr=ref.get(std_key), fmt=marker, color="k",
                            capsize=3, label=plabel)
        ax.set_xticks(x, names, rotation=30, ha="right")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize="small")
    fig.tight_layout()
    return _save(fig, path)


def plot_tradeoff(sweep: Sequence[Mapping[str, Any]] | Mapping[str, Any],
                  path: str | os.PathLike[str]) -> Path:
    """Crash rate against intervention rate over the ``d_f`` sweep, points labelled by d_f.

    Args:
        sweep: :func:`~guardian_policy.experiment.summary.sweep_summary`'s list (or a
            ``results.json`` object, whose ``"sweep"`` is used).
        path: PNG to write.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    if isinstance(sweep, Mapping):
        sweep = sweep.get("sweep") or []
    if not isinstance(sweep, Sequence) or not sweep:
        raise ValueError("sweep must be a non-empty list of sweep_summary rows "
                         f"({{'d_f', 'risk_level', 'risk_ci', 'intervention_rate', ...}}). "
                         f"Got {sweep!r}.")
    fig = _figure((6.0, 4.5))
    ax = fig.subplots()
    by_cond: dict[str, list[Mapping[str, Any]]] = {}
    for row in sweep:
        by_cond.setdefault(str(row.get("condition", "sweep")), []).append(row)
    for cond in condition_order(by_cond):
        rows = sorted(by_cond[cond], key=lambda r: _f(r["d_f"]))
        xi = np.array([_f(r["intervention_rate"]) for r in rows])
        yr = np.array([_f(r["risk_level"]) for r in rows])
        ax.errorbar(xi, yr, yerr=_ci_err(yr, [r.get("risk_ci") for r in rows]), fmt="o-",
                    capsize=3, label=cond)
        for r, xv, yv in zip(rows, xi, yr, strict=True):
            ax.annotate(f"d_f={_f(r['d_f']):.3g}", (xv, yv), textcoords="offset points",
                        xytext=(4, 4), fontsize="x-small")
    ax.set_xlabel("intervention rate (fraction of steps with I = 1)")
    ax.set_ylabel("crash rate (risk level)")
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize="small")
    ax.set_title("safety vs. intervention trade-off over d_f")
    return _save(fig, path)


def _trace_array(trace: Mapping[str, Any], key: str, shape_tail: tuple[int, ...],
                 T: int | None) -> np.ndarray:
    if key not in trace:
        raise ValueError(f"trace must have key {key!r}. Got keys {sorted(trace)}.")
    a = np.asarray(trace[key], dtype=float)
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail or (T is not None and a.shape[0] != T):
        want = ("T" if T is None else str(T),) + tuple(str(s) for s in shape_tail)
        raise ValueError(f"trace[{key!r}] must have shape ({', '.join(want)}). Got {a.shape}.")
    return a


def _spans(t: np.ndarray, on: np.ndarray) -> list[tuple[float, float]]:
    """``(start, end)`` times of the runs where ``on`` is True, shape ``(T,)`` each."""
    spans, start = [], None
    for i, v in enumerate(on):
        if v and start is None:
            start = t[i]
        if not v and start is not None:
            spans.append((start, t[i]))
            start = None
    if start is not None:
        spans.append((start, t[-1]))
    return spans


def plot_timeline(trace: Mapping[str, Any], path: str | os.PathLike[str], d_f: float,
                  action_names: Sequence[str] = ("roll", "pitch")) -> Path:
    """One flight over time: attention distance vs ``d_f``, I(t), each action component.

    Args:
        trace: ``t (T,)`` seconds; ``distance (T,)`` attention-center distance (nan where
            undefined); ``intervention (T,)`` in [0, 1]; ``pilot_action (T, m)`` and
            ``applied_action (T, m)`` (``m = len(action_names)``); ``events``: list of
            ``{"t": float, "kind": "waypoint" | "crash" | "fallback" | "success"}`` (may be
            absent).
        path: PNG to write.
        d_f: intervention threshold drawn on the distance panel.
        action_names: the action components, one panel each (CanyonRun: roll, pitch).

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    if not isinstance(trace, Mapping):
        raise ValueError(f"trace must be a dict of arrays. Got {type(trace).__name__}.")
    t = _trace_array(trace, "t", (), None)
    T = t.shape[0]
    if T < 1:
        raise ValueError("trace['t'] must hold at least one time step. Got shape (0,).")
    dist = _trace_array(trace, "distance", (), T)
    inter = _trace_array(trace, "intervention", (), T)
    names = [str(n) for n in action_names]
    if not names:
        raise ValueError("action_names must name at least one action component. Got none.")
    u_r = _trace_array(trace, "pilot_action", (len(names),), T)
    u = _trace_array(trace, "applied_action", (len(names),), T)
    if not np.isfinite(float(d_f)):
        raise ValueError(f"d_f must be a finite float. Got {d_f!r}.")
    events = list(trace.get("events") or [])
    for i, e in enumerate(events):
        if not isinstance(e, Mapping) or "t" not in e or e.get("kind") not in _EVENT_STYLE:
            raise ValueError(f"trace['events'][{i}] must be {{'t': float, 'kind': one of "
                             f"{sorted(_EVENT_STYLE)}}}. Got {e!r}.")

    fig = _figure((9.0, 2.0 * (2 + len(names))))
    axes = fig.subplots(2 + len(names), 1, sharex=True)
    ax_d, ax_i = axes[:2]
    ax_d.plot(t, dist, color="tab:blue", label="attention distance d")
    ax_d.axhline(float(d_f), color="k", ls="--", lw=1, label=f"d_f = {float(d_f):.3g}")
    for a, b in _spans(t, inter > 0.5):
        ax_d.axvspan(a, b, color="tab:orange", alpha=0.2, lw=0)
    ax_d.set_ylabel("distance")
    ax_d.legend(fontsize="small", loc="upper right")
    ax_i.step(t, inter, where="post", color="tab:orange")
    ax_i.set_ylim(-0.05, 1.05)
    ax_i.set_ylabel("I(t)")
    for j, (ax, name) in enumerate(zip(axes[2:], names, strict=True)):
        ax.plot(t, u_r[:, j], color="tab:gray", label="pilot u_R")
        ax.plot(t, u[:, j], color="tab:green", label="applied u")
        ax.set_ylabel(name)
        ax.legend(fontsize="small", loc="upper right")
    seen: set[str] = set()
    for e in events:
        color, ls = _EVENT_STYLE[e["kind"]]
        for ax in axes:
            ax.axvline(float(e["t"]), color=color, ls=ls, lw=1,
                       label=None if e["kind"] in seen or ax is not ax_i else e["kind"])
        seen.add(e["kind"])
    if seen:
        ax_i.legend(fontsize="small", loc="upper right")
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    return _save(fig, path)


def _background(obs: np.ndarray) -> np.ndarray:
    """RGB ``(H, W, 3)``: channel 0 as grey depth, channel 1 waypoint pixels in yellow."""
    grey = np.clip(obs[0], 0.0, 1.0)
    rgb = np.repeat(grey[..., None], 3, axis=-1)
    if obs.shape[0] > 1:
        wp = obs[1] > 0.5
        rgb[wp] = (1.0, 0.85, 0.0)
    return rgb


def plot_saliency_pairs(examples: Sequence[Mapping[str, Any]],
                        path: str | os.PathLike[str]) -> Path:
    """Grid of observations with CfC and LSTM saliency overlays, one row per example.

    Args:
        examples: dicts ``{"observation": (C, H, W) in [0, 1] (C >= 1; channel 0 depth,
            channel 1 waypoint mask), "cfc": (H, W) saliency, "lstm": (H, W) saliency,
            "title": str}``.
        path: PNG to write.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    if isinstance(examples, Mapping) or not isinstance(examples, Sequence) or not examples:
        raise ValueError("examples must be a non-empty list of {'observation', 'cfc', 'lstm', "
                         f"'title'}} dicts. Got {examples!r}.")
    rows = []
    for i, ex in enumerate(examples):
        missing = [k for k in ("observation", "cfc", "lstm") if k not in ex]
        if missing:
            raise ValueError(f"examples[{i}] lacks key(s) {missing}. Got keys {sorted(ex)}.")
        obs = np.asarray(ex["observation"], dtype=float)
        if obs.ndim != 3:
            raise ValueError(f"examples[{i}]['observation'] must have shape (C, H, W). "
                             f"Got {obs.shape}.")
        maps = {}
        for k in ("cfc", "lstm"):
            m = np.asarray(ex[k], dtype=float)
            if m.shape != obs.shape[1:]:
                raise ValueError(f"examples[{i}][{k!r}] must have shape {obs.shape[1:]} "
                                 f"(the observation's H, W). Got {m.shape}.")
            m = np.nan_to_num(m)
            # Each map on its own scale: VBP magnitudes differ between networks.
            span = m.max() - m.min()
            maps[k] = (m - m.min()) / span if span > 0 else np.zeros_like(m)
        rows.append((_background(obs), maps, str(ex.get("title", f"example {i}"))))

    n = len(rows)
    h, w = rows[0][0].shape[:2]
    width = 9.0
    fig = _figure((width, max(1.5, n * width / 3 * h / w + 0.4 * n)))
    axes = fig.subplots(n, 3, squeeze=False)
    for r, (bg, maps, title) in enumerate(rows):
        axes[r, 0].imshow(bg)
        axes[r, 0].set_ylabel(title, fontsize="small")
        for c, k in ((1, "cfc"), (2, "lstm")):
            axes[r, c].imshow(bg.mean(axis=-1), cmap="gray", vmin=0.0, vmax=1.0)
            # Per-pixel alpha: low saliency stays see-through, so the scene shows.
            axes[r, c].imshow(maps[k], cmap="inferno", alpha=0.1 + 0.8 * maps[k], vmin=0.0,
                              vmax=1.0)
        for ax in axes[r]:
            ax.set_xticks([])
            ax.set_yticks([])
    for c, name in enumerate(("observation", "CfC saliency", "LSTM saliency")):
        axes[0, c].set_title(name)
    fig.tight_layout()
    return _save(fig, path)

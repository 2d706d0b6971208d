"""``guardian-policy demo``: the simulated pilots of ``recipes/pilots.yaml`` flying CanyonRun alone.

The baseline the paper's experiment (``make demo``, :mod:`guardian_policy.experiment`) builds
on: the six simulated pilot profiles and the privileged expert fly the same held-out canyons
(seeds from 0; the expert was tuned on seeds >= 10,000), without a guardian; the command
prints the table (crash rate with a Wilson 95% interval, waypoints, reward, share of time
distracted) and writes ``results.json``, ``results.md`` and plots into ``--out``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from guardian_policy.apps.fly import EpisodeResult, fly_episode, fly_many
from guardian_policy.utils.stats import wilson_interval

ENV_ID = "guardian_policy/CanyonRun-v0"


def summarize(results: list[EpisodeResult]) -> dict[str, dict]:
    """Per-pilot figures, in first-seen order."""
    table: dict[str, dict] = {}
    for name in dict.fromkeys(r.pilot for r in results):
        rows = [r for r in results if r.pilot == name]
        crashes = sum(r.crash for r in rows)
        rewards = np.array([r.reward for r in rows])
        table[name] = {
            "episodes": len(rows),
            "crash_rate": crashes / len(rows),
            "crash_ci": wilson_interval(crashes, len(rows)),
            "waypoint_fraction": sum(r.waypoints_caught for r in rows) / max(sum(r.waypoints_total for r in rows), 1),
            "reward_mean": float(rewards.mean()),
            "reward_std": float(rewards.std(ddof=1)) if len(rows) > 1 else 0.0,
            "distracted_fraction": float(np.mean([r.distracted_fraction for r in rows])),
            "crash_causes": {c: sum(r.crash_cause == c for r in rows) for c in sorted({r.crash_cause for r in rows if r.crash})},
        }
    return table


def markdown_table(table: dict[str, dict]) -> str:
    lines = ["| pilot | episodes | crash rate (95% CI) | waypoints caught | reward mean ± std | time distracted |",
             "|---|---|---|---|---|---|"]
    for name, row in table.items():
        lo, hi = row["crash_ci"]
        lines.append(f"| {name} | {row['episodes']} | {row['crash_rate']:.0%} ({lo:.0%}-{hi:.0%}) | "
                     f"{row['waypoint_fraction']:.0%} | {row['reward_mean']:.3f} ± {row['reward_std']:.3f} | "
                     f"{row['distracted_fraction']:.1%} |")
    return "\n".join(lines)


def _plots(out: Path, table: dict[str, dict], trace: dict, trace_pilot: str) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(table)
    rates = [table[n]["crash_rate"] for n in names]
    # rounding can put a Wilson bound a hair past the rate at 0% or 100%
    err = np.array([[r - table[n]["crash_ci"][0], table[n]["crash_ci"][1] - r]
                    for n, r in zip(names, rates, strict=True)]).T.clip(min=0.0)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.bar(names, rates, yerr=err, capsize=4, color="#4c72b0")
    ax.set_ylabel("crash rate (Wilson 95% CI)")
    ax.set_title("CanyonRun, pilots flying alone")
    ax.tick_params(axis="x", rotation=30)
    fig.tight_layout()
    fig.savefig(out / "crash_rates.png", dpi=120)
    plt.close(fig)

    t, u, gaze, distracted = trace["t"], trace["action"], trace["gaze"], trace["distracted"]
    fig, axes = plt.subplots(3, 1, figsize=(10, 6), sharex=True)
    for ax in axes:
        for start, end in _spans(t, distracted):
            ax.axvspan(start, end, color="orange", alpha=0.25, lw=0)
    axes[0].plot(t, u[:, 0], label="roll")
    axes[0].plot(t, u[:, 1], label="pitch")
    axes[0].set_ylabel("stick")
    axes[0].legend(loc="upper right")
    valid = gaze[:, 2].astype(bool)
    axes[1].plot(t[valid], gaze[valid, 0], ".", ms=2, label="gaze x")
    axes[1].plot(t[valid], gaze[valid, 1], ".", ms=2, label="gaze y")
    axes[1].set_ylabel("gaze (valid)")
    axes[1].legend(loc="upper right")
    axes[2].plot(t, trace["position"][:, 2])
    axes[2].set_ylabel("altitude (m)")
    axes[2].set_xlabel("time (s); orange: distracted")
    fig.suptitle(f"one flight of {trace_pilot}")
    fig.tight_layout()
    fig.savefig(out / "flight_timeline.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(trace["position"][:, 0], trace["position"][:, 1])
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"ground track, {trace_pilot}")
    fig.tight_layout()
    fig.savefig(out / "ground_track.png", dpi=120)
    plt.close(fig)
    return ["crash_rates.png", "flight_timeline.png", "ground_track.png"]


def _spans(t: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    spans, start = [], None
    for ti, m in zip(t, mask, strict=True):
        if m and start is None:
            start = ti
        if not m and start is not None:
            spans.append((start, ti))
            start = None
    if start is not None:
        spans.append((start, float(t[-1])))
    return spans


def run_demo(out: str | Path = "outputs/demo", episodes: int | None = None, seed: int | None = None,
             workers: int = 2) -> dict:
    """Fly every profile and the expert on ``episodes`` seeds from ``seed``; write the outputs."""
    from guardian_policy.pilots import load_profiles

    episodes = 20 if episodes is None else int(episodes)
    seed = 0 if seed is None else int(seed)
    if episodes < 1:
        raise ValueError(f"episodes must be positive. Got {episodes}.")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pilots = ["expert", *load_profiles()]
    seeds = list(range(seed, seed + episodes))
    start = time.perf_counter()
    results = fly_many(ENV_ID, pilots, seeds, workers=workers)
    table = summarize(results)
    md = markdown_table(table)
    print(md)
    report = {"env": ENV_ID, "seeds": seeds, "pilots": pilots, "table": table,
              "episodes": [r.__dict__ for r in results]}
    # the figures are written before the plots, so a plotting failure loses nothing
    (out / "results.json").write_text(json.dumps(report, indent=2))
    (out / "results.md").write_text(
        "# CanyonRun: simulated pilots flying alone\n\n" + md
        + f"\n\nSeeds {seeds[0]}..{seeds[-1]} (held out from the expert's tuning seeds >= 10,000).\n")
    trace_pilot = list(load_profiles())[0]
    _, trace = fly_episode(ENV_ID, trace_pilot, seeds[0], trace=True)
    report["plots"] = _plots(out, table, trace, trace_pilot)
    report["seconds"] = time.perf_counter() - start
    (out / "results.json").write_text(json.dumps(report, indent=2))
    print(f"\n{len(results)} flights in {report['seconds']:.0f} s; outputs in {out}")
    return report

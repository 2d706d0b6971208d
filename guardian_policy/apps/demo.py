"""``guardian-policy demo [--env canyon|forest]``: the simulated pilots flying alone.

The baseline the paper's experiments build on (:mod:`guardian_policy.experiment`; ``make
demo`` runs the canyon's): the six shipped simulated pilot profiles
(``guardian_policy/pilots/profiles.yaml``) and the env's privileged expert fly the same
held-out worlds (seeds from 0; both experts were tuned on seeds >= 10,000), without a
guardian. The command prints the table (crash rate with a
Wilson 95% interval, what the env reports of the task, reward, share of time distracted)
and writes ``results.json``, ``results.md`` and plots into ``--out``.

==========  ===================================  ==========================================
``--env``   env                                  task figure of the table
==========  ===================================  ==========================================
``canyon``  ``guardian_policy/CanyonRun-v0``     waypoints caught
``forest``  ``guardian_policy/ForestTarget-v0``  target (the red chair) reached, Wilson CI
==========  ===================================  ==========================================

The profiles describe the person, not the vehicle (:mod:`guardian_policy.pilots.registry`),
so the same six fly either env, each around that env's expert. The env is made with its
defaults (ForestTarget: 72x128, 10 Hz, 60 s; the pilots do not read the image, so its size
changes no flight here);
its start point and season are the ones the seed draws, not the experiment's schedule
(:func:`guardian_policy.envs.forest.world.evaluation_schedule`).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from guardian_policy.apps.fly import EpisodeResult, fly_episode, fly_many
from guardian_policy.envs import CANYON_RUN_ID, FOREST_TARGET_ID
from guardian_policy.experiment.envs import experiment_env
from guardian_policy.pilots import load_profiles
from guardian_policy.utils.stats import wilson_interval

#: ``--env`` name -> gymnasium id (the short names ``guardian-policy play`` takes)
ENVS: dict[str, str] = {"canyon": CANYON_RUN_ID, "forest": FOREST_TARGET_ID}


def summarize(results: list[EpisodeResult]) -> dict[str, dict]:
    """Per-pilot figures, in first-seen order.

    ``waypoint_fraction`` where the flights report waypoints (CanyonRun), ``success_rate``
    and its Wilson ``success_ci`` where they report success (ForestTarget).
    """
    table: dict[str, dict] = {}
    for name in dict.fromkeys(r.pilot for r in results):
        rows = [r for r in results if r.pilot == name]
        crashes = sum(r.crash for r in rows)
        rewards = np.array([r.reward for r in rows])
        row = {"episodes": len(rows), "crash_rate": crashes / len(rows),
               "crash_ci": wilson_interval(crashes, len(rows))}
        # None marks a figure the env does not report; summing it would be meaningless
        if all(r.waypoints_total is not None for r in rows):
            row["waypoint_fraction"] = (sum(r.waypoints_caught for r in rows)
                                        / max(sum(r.waypoints_total for r in rows), 1))
        if all(r.success is not None for r in rows):
            successes = sum(r.success for r in rows)
            row["success_rate"] = successes / len(rows)
            row["success_ci"] = wilson_interval(successes, len(rows))
        row.update({
            "reward_mean": float(rewards.mean()),
            "reward_std": float(rewards.std(ddof=1)) if len(rows) > 1 else 0.0,
            "distracted_fraction": float(np.mean([r.distracted_fraction for r in rows])),
            "crash_causes": {c: sum(r.crash_cause == c for r in rows) for c in sorted({r.crash_cause for r in rows if r.crash})},
        })
        table[name] = row
    return table


def _rate_ci(rate: float, ci: tuple[float, float]) -> str:
    return f"{rate:.0%} ({ci[0]:.0%}-{ci[1]:.0%})"


def markdown_table(table: dict[str, dict]) -> str:
    """The :func:`summarize` table in Markdown, with the task columns its rows have."""
    rows = list(table.values())
    waypoints = bool(rows) and all("waypoint_fraction" in r for r in rows)
    success = bool(rows) and all("success_rate" in r for r in rows)
    head = ["pilot", "episodes", "crash rate (95% CI)"]
    if waypoints:
        head.append("waypoints caught")
    if success:
        head.append("target reached (95% CI)")
    head += ["reward mean ± std", "time distracted"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, row in table.items():
        cells = [name, str(row["episodes"]), _rate_ci(row["crash_rate"], row["crash_ci"])]
        if waypoints:
            cells.append(f"{row['waypoint_fraction']:.0%}")
        if success:
            cells.append(_rate_ci(row["success_rate"], row["success_ci"]))
        cells += [f"{row['reward_mean']:.3f} ± {row['reward_std']:.3f}", f"{row['distracted_fraction']:.1%}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _plots(out: Path, table: dict[str, dict], trace: dict, trace_pilot: str, title: str,
           action_names: tuple[str, ...]) -> list[str]:
    # plotting loads only when a figure is drawn
    import matplotlib

    matplotlib.use("Agg")
    # plotting loads only when a figure is drawn
    import matplotlib.pyplot as plt

    names = list(table)
    rates = [table[n]["crash_rate"] for n in names]
    # rounding can put a Wilson bound a hair past the rate at 0% or 100%
    err = np.array([[r - table[n]["crash_ci"][0], table[n]["crash_ci"][1] - r]
                    for n, r in zip(names, rates, strict=True)]).T.clip(min=0.0)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.bar(names, rates, yerr=err, capsize=4, color="#4c72b0")
    ax.set_ylabel("crash rate (Wilson 95% CI)")
    ax.set_title(f"{title}, pilots flying alone")
    ax.tick_params(axis="x", rotation=30)
    fig.tight_layout()
    fig.savefig(out / "crash_rates.png", dpi=120)
    plt.close(fig)

    t, u, gaze, distracted = trace["t"], trace["action"], trace["gaze"], trace["distracted"]
    fig, axes = plt.subplots(3, 1, figsize=(10, 6), sharex=True)
    for ax in axes:
        for start, end in _spans(t, distracted):
            ax.axvspan(start, end, color="orange", alpha=0.25, lw=0)
    for i, name in enumerate(action_names):
        axes[0].plot(t, u[:, i], label=name)
    axes[0].set_ylabel("action")
    axes[0].legend(loc="upper right")
    valid = gaze[:, 2].astype(bool)
    axes[1].plot(t[valid], gaze[valid, 0], ".", ms=2, label="gaze x")
    axes[1].plot(t[valid], gaze[valid, 1], ".", ms=2, label="gaze y")
    axes[1].set_ylabel("gaze (valid)")
    axes[1].legend(loc="upper right")
    axes[2].plot(t, trace["position"][:, 2])
    axes[2].set_ylabel("altitude (m)")
    axes[2].set_xlabel("time (s); orange: distracted")
    fig.suptitle(f"one {title} flight of {trace_pilot}")
    fig.tight_layout()
    fig.savefig(out / "flight_timeline.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(trace["position"][:, 0], trace["position"][:, 1])
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{title} ground track, {trace_pilot}")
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


def run_demo(out: str | Path | None = None, episodes: int | None = None, seed: int | None = None,
             workers: int = 2, *, env: str = "canyon", env_kwargs: dict | None = None) -> dict:
    """Fly every profile and the expert of ``env`` on ``episodes`` seeds from ``seed``; write
    the outputs.

    Args:
        out: output folder; None: ``outputs/demo`` for CanyonRun, ``outputs/demo_forest`` for
            ForestTarget (so that one env's run does not overwrite the other's).
        episodes: flights per pilot (None: 20).
        seed: the first world seed (None: 0).
        workers: worker processes.

    Keyword Args:
        env: a name of :data:`ENVS` (``"canyon"`` or ``"forest"``).
        env_kwargs: ``gym.make`` keyword arguments (e.g. ForestTarget's ``max_time`` for
            short flights); None: the env's defaults.

    Returns:
        The report written to ``results.json``: ``env`` (gymnasium id), ``env_kwargs``,
        ``seeds``, ``pilots``, ``table`` (:func:`summarize`), ``episodes``, ``plots``,
        ``seconds``.

    Raises:
        ValueError: ``env`` is not a name of :data:`ENVS`, or ``episodes`` is not positive.
    """
    if env not in ENVS:
        raise ValueError(f"env must be one of {sorted(ENVS)}. Got {env!r}.")
    episodes = 20 if episodes is None else int(episodes)
    seed = 0 if seed is None else int(seed)
    if episodes < 1:
        raise ValueError(f"episodes must be positive. Got {episodes}.")
    env_id = ENVS[env]
    # the experiment's description of the env already names it and its action components
    described = experiment_env(env_id)
    out = Path(out if out is not None else ("outputs/demo" if env == "canyon" else f"outputs/demo_{env}"))
    out.mkdir(parents=True, exist_ok=True)
    env_kwargs = dict(env_kwargs or {})
    pilots = ["expert", *load_profiles()]
    seeds = list(range(seed, seed + episodes))
    start = time.perf_counter()
    results = fly_many(env_id, pilots, seeds, workers=workers, env_kwargs=env_kwargs)
    table = summarize(results)
    md = markdown_table(table)
    print(md)
    report = {"env": env_id, "env_kwargs": env_kwargs, "seeds": seeds, "pilots": pilots, "table": table,
              "episodes": [r.__dict__ for r in results]}
    # the figures are written before the plots, so a plotting failure loses nothing
    (out / "results.json").write_text(json.dumps(report, indent=2))
    (out / "results.md").write_text(
        f"# {described.name}: simulated pilots flying alone\n\n" + md
        + f"\n\nSeeds {seeds[0]}..{seeds[-1]} (held out from the expert's tuning seeds >= 10,000).\n")
    trace_pilot = list(load_profiles())[0]
    _, trace = fly_episode(env_id, trace_pilot, seeds[0], env_kwargs, trace=True)
    report["plots"] = _plots(out, table, trace, trace_pilot, described.name, described.action_names)
    report["seconds"] = time.perf_counter() - start
    (out / "results.json").write_text(json.dumps(report, indent=2))
    print(f"\n{len(results)} flights in {report['seconds']:.0f} s; outputs in {out}")
    return report

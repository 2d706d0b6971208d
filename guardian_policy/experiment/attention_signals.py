"""What each attention signal tells the switch: the pilot's gaze against ``f_R``'s saliency.

    python -m guardian_policy.experiment.attention_signals recipes/experiment_forest.yaml \\
        --rounds 8 --json outputs/forest/attention_signals.json

The switch hands the stick to the guardian when the pilot's attention ``d_R`` is far from
the guardian's ``d_G`` (or unknown). ``attention_gated_gaze`` takes ``d_R`` from the
simulated pilot's eyes, ``attention_gated_saliency`` from the saliency center of ``f_R``,
a network trained to imitate the pilot from the same images. Here both signals are measured
on the same flights: every profile's pilot flies alone (``I = 0``; the guardian and ``f_R``
compute beside it) on the experiment's env and seeds (``first_seed`` ..), and every step
gives

==================  ==========================================================================
``gaze``            ``||d_R - d_G||`` with ``d_R`` the gaze (the switch's rule: unknown
                    when missing, off the image or older than ``max_stale_s``)
``saliency``        ``||d_R - d_G||`` with ``d_R`` ``f_R``'s VisualBackProp center
``distracted``      the pilot's eyes are off the scene (the simulated pilot's own flag)
``crash ahead``     the flight crashes within the next ``horizon_s`` seconds
==================  ==========================================================================

For each signal and each event: the AUROC (the chance that a step with the event has the
larger distance than a step without it; 0.5: the signal says nothing of the event), with a
95% interval from a bootstrap over flights, and the share of the steps above the
experiment's threshold (``d_f`` for the gaze, ``d_f_saliency`` for the saliency) with and
without the event: the switch's hits and false alarms. An unknown attention counts as the
largest distance (``UNKNOWN``): the switch hands over on it. Steps where the guardian's
own center is unknown are left out (the switch then falls back to the pilot).
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict
from tqdm import tqdm

from guardian_policy.coop.attention_sources import SaliencyAttention
from guardian_policy.coop.switch import pilot_attention
from guardian_policy.experiment.config import ExperimentConfig
from guardian_policy.experiment.envs import experiment_env
from guardian_policy.experiment.runner import (
    Cell,
    CellController,
    build_policy,
    load_models,
    make_env,
)
from guardian_policy.experiment.stats import cliffs_delta, cluster_bootstrap_ci
from guardian_policy.keys import (
    CENTER_KEY,
    IS_INIT_KEY,
    PILOT_CENTER_KEY,
    PILOT_STATE_KEY,
    PILOT_VALID_KEY,
)
from guardian_policy.pilots import make_pilot
from guardian_policy.pilots.flight import episode_record, fly_lockstep
from guardian_policy.utils.files import write_json
from guardian_policy.utils.recipes import RecipeError, parse_recipe

UNKNOWN = 2.0
"""The distance an unknown attention counts as: beyond any two points of the unit image (1.41)."""
SIGNALS = ("gaze", "saliency")
EVENTS = ("distracted", "crash_ahead")


@dataclass
class StepLog:
    """Per-step figures of a batch of flights, one list per flight."""

    gaze: list[list[float]]
    saliency: list[list[float]]
    distracted: list[list[bool]]

    @classmethod
    def empty(cls, n: int) -> StepLog:
        return cls([[] for _ in range(n)], [[] for _ in range(n)], [[] for _ in range(n)])


class _SignalController(CellController):
    """A pilot-alone cell whose every step also runs ``f_R`` and logs both distances."""

    def __init__(self, *args: Any, f_R: Any, max_stale_s: float, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.saliency = SaliencyAttention(f_R, observation_key=self.obs_key)
        self.max_stale_s = max_stale_s

    def reset(self, seeds: Any) -> None:
        super().reset(seeds)
        n = len(seeds)
        self.r_td = TensorDict({IS_INIT_KEY: torch.ones(n, 1, dtype=torch.bool)}, [n])
        self.log = StepLog.empty(n)

    def act(self, observations: list[Any], infos: list[dict], active: np.ndarray) -> np.ndarray:
        action = super().act(observations, infos, active)
        td, r_td = self.td, self.r_td
        if self.steps > 1:
            r_td = TensorDict({PILOT_STATE_KEY: r_td.get(("next", PILOT_STATE_KEY)),
                               IS_INIT_KEY: torch.zeros(len(active), 1, dtype=torch.bool)}, r_td.batch_size)
        r_td.set(self.obs_key, td.get(self.obs_key))
        r_td.set("state", td.get("state"))
        with torch.no_grad():
            self.saliency(r_td)
        self.r_td = r_td
        c_G = td.get(CENTER_KEY)
        _, _, d_sal = pilot_attention(r_td.get(PILOT_CENTER_KEY).to(c_G.dtype),
                                      torch.nan_to_num(c_G, nan=0.5), r_td.get(PILOT_VALID_KEY), None,
                                      self.max_stale_s)
        known_G = torch.isfinite(c_G).all(-1).numpy()
        d_gaze = np.nan_to_num(self.distance.astype(np.float64), nan=UNKNOWN)
        d_sal = np.nan_to_num(d_sal.numpy().astype(np.float64), nan=UNKNOWN)
        for i, pilot in enumerate(self.pilots):
            if active[i]:
                # a step whose guardian center is unknown is kept as NaN to keep the indices
                self.log.gaze[i].append(float(d_gaze[i]) if known_G[i] else np.nan)
                self.log.saliency[i].append(float(d_sal[i]) if known_G[i] else np.nan)
                self.log.distracted[i].append(bool(getattr(pilot, "distracted", False)))
        return action


def fly_profile(cfg: ExperimentConfig, profile: str, seeds: list[int]) -> list[dict[str, Any]]:
    """Fly ``profile``'s pilot alone on ``seeds`` in lockstep; one record per flight with its
    per-step ``gaze``, ``saliency`` (T,) distances, ``distracted`` (T,) and its outcome."""
    models = load_models(cfg.guardian, cfg.pilot_model)
    if models.f_R is None:
        raise ValueError(f"pilot_model must name f_R (the pilot-imitation network). Got {cfg.pilot_model!r}.")
    spec = experiment_env(cfg.env_id)
    cell = Cell("pilot_alone", profile, tuple(seeds), d_f=cfg.gating.d_f)
    envs = [make_env(cfg) for _ in seeds]
    try:
        policy = build_policy(cfg, cell, models, envs[0])
        ctrl = _SignalController(policy, [make_pilot(profile, env) for env in envs],
                                 models.guardian.config.observation_key, spec.image_key,
                                 float(envs[0].unwrapped.dt), int(envs[0].action_space.shape[0]),
                                 cfg.gating.guardian_weight, f_R=models.f_R, max_stale_s=cfg.gating.max_stale_s)
        flights = fly_lockstep(ctrl, envs, seeds, options=[spec.options_for(int(s)) for s in seeds])
    finally:
        for env in envs:
            env.close()
    dt = float(ctrl.dt)
    out = []
    for i, flight in enumerate(flights):
        rec = episode_record(flight, spec)
        out.append({"profile": profile, "seed": int(flight.seed), "crash": bool(rec["crash"]),
                    "success": bool(rec.get("success", False)), "dt": dt,
                    "gaze": np.asarray(ctrl.log.gaze[i]), "saliency": np.asarray(ctrl.log.saliency[i]),
                    "distracted": np.asarray(ctrl.log.distracted[i], dtype=bool)})
    return out


def step_table(flights: list[dict[str, Any]], horizon_s: float) -> dict[str, np.ndarray]:
    """The flights' steps as columns (N,): ``flight`` index, each signal, each event.

    ``crash_ahead`` is True on the steps of a crashed flight from ``horizon_s`` before its
    last step on (a flight's last step is the one that crashed).
    """
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("flight", *SIGNALS, *EVENTS)}
    for j, f in enumerate(flights):
        t = len(f["gaze"])
        steps_left = np.arange(t)[::-1]  # 0 on the last step
        cols["flight"].append(np.full(t, j))
        for s in SIGNALS:
            cols[s].append(np.asarray(f[s], dtype=np.float64))
        cols["distracted"].append(np.asarray(f["distracted"], dtype=bool))
        cols["crash_ahead"].append(np.full(t, f["crash"]) & (steps_left * f["dt"] < horizon_s))
    table = {k: np.concatenate(v) if v else np.zeros(0) for k, v in cols.items()}
    keep = np.isfinite(table["gaze"]) & np.isfinite(table["saliency"])
    return {k: v[keep] for k, v in table.items()}


def signal_figures(table: dict[str, np.ndarray], thresholds: dict[str, float],
                   n_boot: int = 1000) -> dict[str, Any]:
    """AUROC (95% CI over flights) and the share above threshold, per signal and event."""
    out: dict[str, Any] = {"steps": int(table["flight"].size)}
    for event in EVENTS:
        pos = table[event]
        ev: dict[str, Any] = {"steps_with": int(pos.sum()), "steps_without": int((~pos).sum())}
        for s in SIGNALS:
            x, y = table[s][pos], table[s][~pos]
            fx, fy = table["flight"][pos], table["flight"][~pos]
            if x.size == 0 or y.size == 0:
                ev[s] = {"auroc": None, "auroc_ci": None}
                continue
            lo, hi = cluster_bootstrap_ci(x, y, fx, fy, "cliffs_delta", n_boot=n_boot)
            ev[s] = {"auroc": (cliffs_delta(x, y) + 1) / 2, "auroc_ci": [(lo + 1) / 2, (hi + 1) / 2],
                     "above_threshold_with": float((x > thresholds[s]).mean()),
                     "above_threshold_without": float((y > thresholds[s]).mean())}
        out[event] = ev
    return out


def measure(cfg: ExperimentConfig, rounds: int, horizon_s: float, progress: bool = True,
            n_boot: int = 1000) -> dict[str, Any]:
    """Fly ``rounds`` seeds of every profile of ``cfg`` and measure both signals (module doc)."""
    if rounds < 1:
        raise ValueError(f"rounds must be a positive integer. Got {rounds}.")
    if not horizon_s > 0:
        raise ValueError(f"horizon_s must be a positive number of seconds. Got {horizon_s}.")
    seeds = list(range(cfg.first_seed, cfg.first_seed + rounds))
    flights: list[dict[str, Any]] = []
    for profile in tqdm(cfg.profiles, disable=not progress, desc="attention signals", unit="profile"):
        flights += fly_profile(cfg, profile, seeds)
    thresholds = {"gaze": cfg.gating.d_f, "saliency": cfg.gating.d_f_saliency}
    result: dict[str, Any] = {
        "env_id": cfg.env_id, "guardian": cfg.guardian, "pilot_model": cfg.pilot_model,
        "profiles": list(cfg.profiles), "seeds": seeds, "horizon_s": horizon_s,
        "thresholds": thresholds, "flights": len(flights),
        "crashes": int(sum(f["crash"] for f in flights)),
        "all": signal_figures(step_table(flights, horizon_s), thresholds, n_boot),
    }
    return result


def format_figures(result: dict[str, Any]) -> str:
    """A markdown table of :func:`measure`'s figures."""
    rows = ["| event | steps with / without | signal | AUROC (95% CI) | above threshold: with / without |",
            "|---|---|---|---|---|"]
    fig = result["all"]
    for event in EVENTS:
        ev = fig[event]
        for s in SIGNALS:
            e = ev[s]
            if e["auroc"] is None:
                rows.append(f"| {event} | {ev['steps_with']} / {ev['steps_without']} | {s} | - | - |")
                continue
            lo, hi = e["auroc_ci"]
            rows.append(f"| {event} | {ev['steps_with']} / {ev['steps_without']} | {s} "
                        f"(> {result['thresholds'][s]:g}) | {e['auroc']:.2f} [{lo:.2f}, {hi:.2f}] | "
                        f"{e['above_threshold_with']:.0%} / {e['above_threshold_without']:.0%} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; prints the table; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="python -m guardian_policy.experiment.attention_signals",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("recipe", help="an experiment recipe (recipes/experiment_forest.yaml)")
    ap.add_argument("--rounds", type=int, default=8, help="seeds per profile (default 8)")
    ap.add_argument("--horizon-s", type=float, default=2.0,
                    help="a crash within this many seconds is 'ahead' (default 2)")
    ap.add_argument("--json", default=None, help="also write the figures to this file")
    ap.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    args, overrides = ap.parse_known_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    try:
        cfg = parse_recipe(ExperimentConfig, [args.recipe, *overrides])
        result = measure(cfg, args.rounds, args.horizon_s, progress=not args.no_progress)
    except (RecipeError, FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"{result['flights']} flights of the pilots alone ({result['crashes']} crashes), "
          f"{result['all']['steps']} steps; crash ahead = within {result['horizon_s']:g} s")
    print(format_figures(result))
    if args.json:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The paper's CfC-vs-LSTM attention comparison, made quantitative.

The paper shows one frame where the CfC's VisualBackProp map sits on the waypoint and the
LSTM's does not. Here both policies look at the same frames (the expert's flights on
``analysis.seeds``, every ``analysis.every``-th frame with a waypoint in view) and three
figures are measured per frame, then compared with a paired Wilcoxon signed-rank test:

- ``mass_near_waypoint``: share of saliency mass within ``radius_px`` of the waypoint's pixels;
- ``entropy``: normalized Shannon entropy of the map (1 = spread evenly, 0 = one pixel);
- ``stability``: SSIM between the map on the clean frame and on the frame with Gaussian
  observation noise (``noise_std``), averaged over ``noise_draws`` draws.

Beside each p-value stand its sizes (:func:`paired_effects`): with a few hundred paired
frames a difference of a hundredth is significant, and only its size says whether it matters.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from guardian_policy.attention.analysis import mass_near, saliency_entropy, stability_under_noise
from guardian_policy.envs.canyon.spec import IMAGE_KEY
from guardian_policy.experiment.config import ExperimentConfig
from guardian_policy.experiment.plots import plot_saliency_pairs
from guardian_policy.experiment.runner import make_env
from guardian_policy.experiment.stats import (
    bootstrap_ci,
    cliffs_delta,
    cluster_bootstrap_ci,
    paired_hodges_lehmann,
)
from guardian_policy.pilots import make_expert
from guardian_policy.pilots.flight import Transition, fly
from guardian_policy.policies.modeling_guardian import GuardianPolicy

EXAMPLES_FILE = "saliency_cfc_vs_lstm.png"
METRICS = ("mass_near_waypoint", "entropy", "stability")


def collect_frames(cfg: ExperimentConfig) -> tuple[np.ndarray, np.ndarray]:
    """Observations (N, 3, H, W) and state vectors (N, S) of the expert's flights with a
    waypoint in view (ray-image channel 1, at most ``analysis.max_waypoint_px`` pixels of it),
    every ``analysis.every``-th such frame."""
    a = cfg.analysis
    env = make_env(cfg)
    images, states = [], []
    seen = [0]  # frames with a waypoint in view so far in this flight

    def keep(t: Transition) -> None:
        obs = t.observation
        if 0 < int((obs[IMAGE_KEY][1] > 0.5).sum()) <= a.max_waypoint_px:
            if seen[0] % a.every == 0:
                images.append(obs[IMAGE_KEY].copy())
                states.append(obs["state"].copy())
            seen[0] += 1

    try:
        expert = make_expert(env)
        for seed in a.seeds:
            seen[0] = 0
            fly(expert, env, int(seed), on_step=keep)
    finally:
        env.close()
    if not images:
        raise ValueError(f"analysis.seeds {a.seeds} gave no frame with a waypoint in view.")
    return np.stack(images).astype(np.float32), np.stack(states).astype(np.float32)


def saliency_fn(policy: GuardianPolicy, states: np.ndarray):
    """``obs (N, C, H, W) -> saliency (N, H, W)``: one step from the zero state per frame
    (VisualBackProp reads the conv stack only, so the recurrent state does not change it)."""
    vec = torch.from_numpy(states)[:, None]

    @torch.no_grad()
    def fn(obs: torch.Tensor) -> np.ndarray:
        return policy.run(torch.as_tensor(obs, dtype=torch.float32)[:, None], proprio=vec)[2][:, 0].numpy()

    return fn


def _figures(values: np.ndarray) -> dict[str, Any]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {"mean": None, "ci": None, "n": 0}
    return {"mean": float(v.mean()), "ci": list(bootstrap_ci(v, n_boot=4000, seed=0)), "n": int(v.size)}


def paired_effects(x: np.ndarray, y: np.ndarray, n_boot: int = 4000) -> dict[str, Any]:
    """Effect sizes of ``x`` against ``y`` measured on the same frames, both ``(N,)`` finite.

    Returns:
        ``{"hl_shift", "hl_ci"}``: the Hodges-Lehmann estimate of the paired differences
        ``x - y`` (the median of their Walsh averages; the signed-rank test's shift) with
        the test's 95% interval; ``{"cliffs_delta", "cliffs_delta_ci"}``: ``P(x > y) -
        P(x < y)`` over all pairs of frames with a 95% percentile bootstrap over frames
        (a frame's two values are drawn together). None where there are no frames.
    """
    if x.size == 0:
        return {"hl_shift": None, "hl_ci": None, "cliffs_delta": None, "cliffs_delta_ci": None}
    shift, ci = paired_hodges_lehmann(x - y)
    frames = np.arange(x.size)
    return {"hl_shift": shift, "hl_ci": list(ci), "cliffs_delta": cliffs_delta(x, y),
            "cliffs_delta_ci": list(cluster_bootstrap_ci(x, y, frames, frames, "cliffs_delta", n_boot))}


def compare_saliency(cfg: ExperimentConfig, out: Path) -> dict[str, Any]:
    """Measure CfC (``cfg.guardian``) against LSTM (``cfg.guardian_lstm``); plot examples.

    Raises:
        FileNotFoundError: one of the policies is neither shipped nor a folder.
    """
    # scipy.stats takes a second to import; only the statistics need it
    from scipy.stats import wilcoxon

    a = cfg.analysis
    models = {"cfc": GuardianPolicy.from_pretrained(cfg.guardian).eval(),
              "lstm": GuardianPolicy.from_pretrained(cfg.guardian_lstm).eval()}
    images, states = collect_frames(cfg)
    mask = images[:, 1] > 0.5
    per_frame: dict[str, dict[str, np.ndarray]] = {}
    maps = {}
    for name, policy in models.items():
        fn = saliency_fn(policy, states)
        sal = fn(torch.from_numpy(images))
        maps[name] = sal
        per_frame[name] = {
            "mass_near_waypoint": mass_near(sal, mask, a.radius_px),
            "entropy": saliency_entropy(sal),
            "stability": stability_under_noise(fn, images, a.noise_std, a.noise_draws, seed=0),
        }
    result: dict[str, Any] = {"frames": int(len(images)), "seeds": list(a.seeds), "radius_px": a.radius_px,
                              "noise_std": a.noise_std, "models": {"cfc": cfg.guardian, "lstm": cfg.guardian_lstm}}
    for metric in METRICS:
        x, y = per_frame["cfc"][metric], per_frame["lstm"][metric]
        ok = np.isfinite(x) & np.isfinite(y)
        diff = x[ok] - y[ok]
        p = float(wilcoxon(x[ok], y[ok]).pvalue) if ok.sum() >= 2 and np.any(diff != 0) else None
        result[metric] = {"cfc": _figures(x), "lstm": _figures(y), "p_wilcoxon": p,
                          **paired_effects(x[ok], y[ok])}
    # examples: evenly spread over the frames (approaches of several waypoints)
    picks = sorted(set(np.linspace(0, len(images) - 1, min(a.examples, len(images))).astype(int).tolist()))
    if cfg.plots and picks:
        plot_saliency_pairs([{"observation": images[i], "cfc": maps["cfc"][i], "lstm": maps["lstm"][i],
                              "title": f"#{i}: {per_frame['cfc']['mass_near_waypoint'][i]:.2f} / "
                                       f"{per_frame['lstm']['mass_near_waypoint'][i]:.2f}"}
                             for i in picks], out / EXAMPLES_FILE)
        result["examples_file"] = EXAMPLES_FILE
    return result

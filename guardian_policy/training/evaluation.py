"""Closed-loop evaluation: a policy (or any pilot) flies the env alone on fixed seeds.

    python -m guardian_policy.training.evaluation canyon_cfc --first-seed 0 --episodes 100
    python -m guardian_policy.training.evaluation expert --first-seed 0 --episodes 100

Figures per run of seeds: ``reward`` (mean episode return: +0.5 per waypoint, +0.0001 per
step), ``crash_rate`` and ``waypoint_fraction`` (caught / total over all episodes), with
95% confidence intervals: a normal interval on the mean reward, Wilson's on the crash rate.
The training loop uses validation seeds 5000..; the model card uses the held-out 0..99.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from guardian_policy.utils.stats import wilson_interval


def summarize(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Aggregate per-episode records (``reward``, ``crash``, ``caught``, ``total``, ``steps``)."""
    n = len(records)
    if n == 0:
        raise ValueError("records must hold at least one episode. Got none.")
    rewards = np.array([r["reward"] for r in records], dtype=np.float64)
    crashes = sum(bool(r["crash"]) for r in records)
    caught = sum(r["caught"] for r in records)
    total = sum(r["total"] for r in records)
    half = 1.96 * rewards.std(ddof=1) / math.sqrt(n) if n > 1 else math.nan
    return {
        "episodes": n,
        "seeds": [r["seed"] for r in records],
        "reward": float(rewards.mean()),
        "reward_ci95": [float(rewards.mean() - half), float(rewards.mean() + half)],
        "reward_std": float(rewards.std()),
        "crash_rate": crashes / n,
        "crash_rate_ci95": list(wilson_interval(crashes, n)),
        "waypoint_fraction": caught / max(total, 1),
        "mean_steps": float(np.mean([r["steps"] for r in records])),
    }


def fly(pilot: Any, env: Any, seed: int) -> dict[str, Any]:
    """One episode of ``pilot`` in ``env`` from ``seed`` (see :func:`guardian_policy.pilots.flight.fly`)."""
    from guardian_policy.pilots.flight import fly as fly_pilot

    return fly_pilot(pilot, env, seed)[0]


def make_eval_env(env_id: str, env_kwargs: dict[str, Any] | None = None):
    """``gymnasium.make(env_id, **env_kwargs)`` after registering the package's envs."""
    import gymnasium as gym

    import guardian_policy.envs  # noqa: F401  (registers guardian_policy/CanyonRun-v0)

    return gym.make(env_id, **(env_kwargs or {}))


def evaluate_policy(
    policy: Any,
    seeds: Sequence[int],
    *,
    env_id: str = "guardian_policy/CanyonRun-v0",
    env_kwargs: dict[str, Any] | None = None,
    observation_key: str = "raycast",
    progress: bool = False,
) -> dict[str, Any]:
    """Fly ``policy`` alone on each seed; return :func:`summarize`'s figures and episodes.

    Args:
        policy: a ``GuardianPolicy`` (flown through ``NetworkPilot``, in eval mode and without
            gradients) or any pilot with ``reset`` and ``act(obs, info)``.
        seeds: the env seeds, one episode each.

    Returns:
        dict with ``reward``, ``reward_ci95``, ``crash_rate``, ``crash_rate_ci95``,
        ``waypoint_fraction``, ``mean_steps``, ``wall_s`` and ``per_episode``.
    """
    import torch
    from tqdm import tqdm

    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must hold at least one seed. Got none.")
    env = make_eval_env(env_id, env_kwargs)
    if isinstance(policy, torch.nn.Module):
        from guardian_policy.pilots import NetworkPilot

        was_training = policy.training
        policy.eval()
        dt = 1.0 / float(getattr(getattr(policy, "config", None), "fps", 20.0))
        pilot = NetworkPilot(policy, observation_key=observation_key, dt=dt)
    else:
        was_training, pilot = None, policy
    t0 = time.perf_counter()
    records = []
    try:
        with torch.no_grad():
            for seed in tqdm(seeds, desc="eval", unit="ep", disable=not progress, leave=False):
                records.append(fly(pilot, env, seed))
    finally:
        env.close()
        if was_training:
            policy.train()
    return {**summarize(records), "wall_s": time.perf_counter() - t0, "per_episode": records}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """CLI: evaluate a shipped policy / folder, or ``expert``, on consecutive seeds."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("policy", help="shipped name, saved-policy folder, or 'expert'")
    ap.add_argument("--first-seed", type=int, default=0, help="first seed (0..99: held-out test)")
    ap.add_argument("--episodes", type=int, default=100, help="number of consecutive seeds")
    ap.add_argument("--mode", default="regular", help="CanyonRun mode")
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    if args.policy == "expert":
        from guardian_policy.envs.canyon.expert import CanyonExpert

        policy: Any = CanyonExpert()
    else:
        from guardian_policy.policies import GuardianPolicy

        policy = GuardianPolicy.from_pretrained(args.policy, write_saliency=False)
    seeds = range(args.first_seed, args.first_seed + args.episodes)
    out = evaluate_policy(policy, seeds, env_kwargs={"mode": args.mode}, progress=True)
    out["policy"] = args.policy
    print(
        f"{args.policy}: reward {out['reward']:.3f} {out['reward_ci95']}, crash rate "
        f"{out['crash_rate']:.3f} {out['crash_rate_ci95']}, waypoints {out['waypoint_fraction']:.3f}"
        f" on seeds {seeds.start}..{seeds.stop - 1} ({out['wall_s']:.0f} s)"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    return out


if __name__ == "__main__":
    main()

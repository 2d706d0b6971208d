"""Evaluate :class:`~guardian_policy.envs.canyon.expert.CanyonExpert` on held-out seeds.

    python -m guardian_policy.envs.canyon.evaluate_expert --episodes 100 --mode regular
    python -m guardian_policy.envs.canyon.evaluate_expert --obstacle-range 300

``--obstacle-range R`` flies the expert blind to the next obstacle until its front face is
within ``R`` m along the track: the bound of a guardian whose sensor resolves obstacles (their
boxes, hence the passage beside them) only that close. The ray image's columns are 3.6 deg
wide, 19 m at 300 m and 38 m at 600 m.

Seeds ``first_seed .. first_seed + episodes - 1`` (default 0..99, the held-out evaluation
seeds; the expert was tuned on seeds >= 10_000). Reports the crash rate ("risk level",
the paper's failure rate over the same flight distance), the fraction of waypoints caught
and the paper's reward (0.5 per waypoint + 0.0001 per step).
"""

from __future__ import annotations

import argparse
import collections
import time
from typing import Any

import numpy as np
from tqdm import tqdm

from guardian_policy.envs.canyon.canyon_run import CanyonRunEnv
from guardian_policy.envs.canyon.expert import CanyonExpert
from guardian_policy.pilots.classic import SensorLimitedPilot
from guardian_policy.pilots.flight import fly
from guardian_policy.utils.files import write_json

OBSTACLE_KEYS = ("obstacle_kind", "obstacle_position", "obstacle_distance", "obstacle_boxes",
                 "obstacle_num_boxes")
"""The info entries that describe the next obstacle (hidden beyond ``obstacle_range``)."""


def evaluate(episodes: int = 100, mode: str = "regular", first_seed: int = 0,
             aircraft: str = "f16", progress: bool = True, obstacle_range: float | None = None,
             **env_kwargs: Any) -> dict[str, Any]:
    """Fly the expert on ``episodes`` consecutive seeds; return summary figures.

    ``obstacle_range``: the expert sees the next obstacle only within this along-track
    distance (m) of its front face (None: always).

    Returns:
        dict with ``crash_rate``, ``waypoint_fraction``, ``mean_reward``, ``std_reward``,
        ``mean_steps``, ``crash_causes`` (cause -> count), ``episodes`` and per-episode
        ``per_episode`` records (:func:`guardian_policy.pilots.flight.fly`'s).
    """
    if episodes < 1:
        raise ValueError(f"episodes must be a positive integer. Got {episodes}.")
    if obstacle_range is not None and not obstacle_range > 0:
        raise ValueError(f"obstacle_range must be a positive distance (m) or None. Got {obstacle_range!r}.")
    env = CanyonRunEnv(mode=mode, aircraft=aircraft, **env_kwargs)
    expert: Any = CanyonExpert()
    if obstacle_range is not None:
        expert = SensorLimitedPilot(expert, OBSTACLE_KEYS,
                                    hide_when=lambda info: float(info["obstacle_distance"]) > obstacle_range)
    records = []
    t0 = time.perf_counter()
    bar = tqdm(range(first_seed, first_seed + episodes), disable=not progress,
               desc=f"expert {mode}", unit="ep")
    for seed in bar:
        record, _ = fly(expert, env, seed)
        records.append(record)
        n_crash = sum(x["crash"] for x in records)
        bar.set_postfix(crash=f"{n_crash}/{len(records)}")
    env.close()
    rewards = np.array([x["reward"] for x in records])
    caught = sum(x["caught"] for x in records)
    total = sum(x["total"] for x in records)
    causes = collections.Counter(x["crash_cause"] for x in records if x["crash_cause"])
    return {
        "mode": mode, "aircraft": aircraft, "episodes": episodes, "obstacle_range": obstacle_range,
        "seeds": [first_seed, first_seed + episodes - 1],
        "crash_rate": sum(x["crash"] for x in records) / episodes,
        "waypoint_fraction": caught / max(total, 1),
        "mean_reward": float(rewards.mean()), "std_reward": float(rewards.std()),
        "mean_steps": float(np.mean([x["steps"] for x in records])),
        "crash_causes": dict(causes), "wall_s": time.perf_counter() - t0,
        "per_episode": records,
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """CLI entry point; prints a summary and returns :func:`evaluate`'s figures."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=100, help="number of seeds")
    ap.add_argument("--mode", default="regular", choices=["regular", "narrow", "gaps"])
    ap.add_argument("--first-seed", type=int, default=0, help="first seed (held-out: 0)")
    ap.add_argument("--aircraft", default="f16", choices=["f16", "c172x"])
    ap.add_argument("--json", default=None, help="also write the figures to this file")
    ap.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    ap.add_argument("--obstacle-range", type=float, default=None,
                    help="the expert sees the next obstacle only within this many metres (default: always)")
    args = ap.parse_args(argv)
    res = evaluate(args.episodes, args.mode, args.first_seed, args.aircraft,
                   progress=not args.no_progress, obstacle_range=args.obstacle_range)
    print(f"mode={res['mode']} aircraft={res['aircraft']} seeds {res['seeds'][0]}.."
          f"{res['seeds'][1]} obstacle_range={res['obstacle_range']}")
    print(f"crash rate        {res['crash_rate']:.3f}  causes {res['crash_causes']}")
    print(f"waypoints caught  {res['waypoint_fraction']:.3f}")
    print(f"reward            {res['mean_reward']:.3f} +- {res['std_reward']:.3f}")
    print(f"steps / episode   {res['mean_steps']:.0f}   wall {res['wall_s']:.1f} s")
    if args.json:
        write_json(args.json, res)
    return res


if __name__ == "__main__":
    main()

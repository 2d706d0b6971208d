"""Evaluate :class:`~guardian_policy.envs.forest.expert.ForestExpert` on held-out forests.

    python -m guardian_policy.envs.forest.evaluate_expert --seeds 20 --first-seed 0

Flies every start point (0-3) of forests ``first_seed .. first_seed + seeds - 1``
(default 0..19, the held-out evaluation seeds; the expert was tuned on seeds >= 10_000),
the paper's protocol of four starts around the chair. Reports the success and crash
rates, crash causes, time to the chair and path figures. The expert reads ``info`` only,
so the image is rendered at a tiny size (``--resolution 18 32``) to save time: the
flights do not depend on the resolution.
"""

from __future__ import annotations

import argparse
import collections
import time
from typing import Any

import numpy as np
from tqdm import tqdm

from guardian_policy.envs.forest.expert import ForestExpert
from guardian_policy.envs.forest.forest_target import ForestTargetEnv
from guardian_policy.pilots.flight import Transition, fly
from guardian_policy.utils.files import write_json


def fly_expert(env: Any, expert: Any, seed: int, start: int,
               season: str | None = None) -> dict[str, Any]:
    """One flight of ``expert`` from start ``start`` of forest ``seed``; its record: the
    flight loop's (:func:`guardian_policy.pilots.flight.fly`) with the straight distance to
    the chair, the path length flown and whether the flight timed out."""
    options: dict[str, Any] = {"start": int(start)}
    if season is not None:
        options["season"] = season
    path: dict[str, Any] = {"length": 0.0, "straight": None, "truncated": False}

    def measure(t: Transition) -> None:
        if path["straight"] is None:
            path["straight"] = float(t.info["distance_to_target"])
        before, after = np.asarray(t.info["position"])[:2], np.asarray(t.next_info["position"])[:2]
        path["length"] += float(np.hypot(*(after - before)))
        path["truncated"] = t.truncated and not t.terminated

    record, _ = fly(expert, env, seed, options=options, on_step=measure)
    return {
        "seed": int(seed), "start": int(start), "season": record["season"],
        "success": record["success"], "crash": record["crash"], "crash_cause": record["crash_cause"],
        "truncated": path["truncated"], "time": record["time"], "reward": record["reward"],
        "steps": record["steps"], "straight_distance": path["straight"], "path_length": path["length"],
        "max_deviation": record["max_deviation"], "max_speed": record["max_speed"],
    }


def evaluate(seeds: int = 20, first_seed: int = 0, starts: tuple[int, ...] = (0, 1, 2, 3),
             season: str | None = None, resolution: tuple[int, int] = (18, 32),
             progress: bool = True, **expert_kwargs: Any) -> dict[str, Any]:
    """Fly the expert from ``starts`` of ``seeds`` consecutive forests; summary figures.

    Returns:
        dict with ``success_rate``, ``crash_rate``, ``timeout_rate``, ``crash_causes``
        (cause -> count), ``mean_time_success`` (s), ``mean_path_ratio`` (path length /
        straight distance over successes), ``flights`` and ``per_flight`` records.
    """
    if seeds < 1:
        raise ValueError(f"seeds must be a positive integer. Got {seeds}.")
    env = ForestTargetEnv(resolution=resolution, season=season)
    expert = ForestExpert(**expert_kwargs)
    records = []
    t0 = time.perf_counter()
    jobs = [(s, k) for s in range(first_seed, first_seed + seeds) for k in starts]
    bar = tqdm(jobs, disable=not progress, desc="forest expert", unit="flight")
    for seed, k in bar:
        records.append(fly_expert(env, expert, seed, k))
        bar.set_postfix(ok=f"{sum(r['success'] for r in records)}/{len(records)}",
                        crash=sum(r["crash"] for r in records))
    env.close()
    n = len(records)
    ok = [r for r in records if r["success"]]
    causes = collections.Counter(r["crash_cause"] for r in records if r["crash_cause"])
    return {
        "seeds": [first_seed, first_seed + seeds - 1], "starts": list(starts), "flights": n,
        "success_rate": len(ok) / n,
        "crash_rate": sum(r["crash"] for r in records) / n,
        "timeout_rate": sum(r["truncated"] for r in records) / n,
        "crash_causes": dict(causes),
        "mean_time_success": float(np.mean([r["time"] for r in ok])) if ok else float("nan"),
        "mean_path_ratio": (float(np.mean([r["path_length"] / r["straight_distance"]
                                           for r in ok])) if ok else float("nan")),
        "wall_s": time.perf_counter() - t0,
        "per_flight": records,
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """CLI entry point; prints a summary and returns :func:`evaluate`'s figures."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=20, help="number of forests")
    ap.add_argument("--first-seed", type=int, default=0, help="first seed (held-out: 0)")
    ap.add_argument("--season", default=None, choices=["spring", "autumn", "winter"],
                    help="force a season (default: drawn per seed)")
    ap.add_argument("--resolution", type=int, nargs=2, default=(18, 32), metavar=("ROWS", "COLS"))
    ap.add_argument("--json", default=None, help="also write the figures to this file")
    ap.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    args = ap.parse_args(argv)
    res = evaluate(args.seeds, args.first_seed, season=args.season,
                   resolution=tuple(args.resolution), progress=not args.no_progress)
    print(f"seeds {res['seeds'][0]}..{res['seeds'][1]} x starts {res['starts']}: "
          f"{res['flights']} flights")
    print(f"success rate  {res['success_rate']:.3f}")
    print(f"crash rate    {res['crash_rate']:.3f}  causes {res['crash_causes']}")
    print(f"timeout rate  {res['timeout_rate']:.3f}")
    print(f"time to chair {res['mean_time_success']:.1f} s   path / straight "
          f"{res['mean_path_ratio']:.2f}   wall {res['wall_s']:.0f} s")
    for r in res["per_flight"]:
        if not r["success"]:
            print(f"  seed {r['seed']} start {r['start']} ({r['season']}): "
                  f"{r['crash_cause'] or 'timeout'} at t={r['time']:.1f} s")
    if args.json:
        write_json(args.json, res)
    return res


if __name__ == "__main__":
    main()

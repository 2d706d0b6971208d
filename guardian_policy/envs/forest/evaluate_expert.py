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
import json
import time
from typing import Any

import numpy as np
from tqdm import tqdm

from guardian_policy.envs.forest.expert import ForestExpert
from guardian_policy.envs.forest.forest_target import ForestTargetEnv


def fly_expert(env: Any, expert: Any, seed: int, start: int,
               season: str | None = None) -> dict[str, Any]:
    """One flight of ``expert`` from start ``start`` of forest ``seed``; its record."""
    options: dict[str, Any] = {"start": int(start)}
    if season is not None:
        options["season"] = season
    obs, info = env.reset(seed=int(seed), options=options)
    expert.reset(int(seed))
    total, steps = 0.0, 0
    straight = float(info["distance_to_target"])
    path, prev = 0.0, np.asarray(info["position"])[:2]
    while True:
        obs, reward, term, trunc, info = env.step(expert.act(obs, info))
        total += float(reward)
        steps += 1
        pos = np.asarray(info["position"])[:2]
        path += float(np.hypot(*(pos - prev)))
        prev = pos
        if term or trunc:
            break
    return {
        "seed": int(seed), "start": int(start), "season": info["season"],
        "success": bool(info["success"]), "crash": bool(info["crash"]),
        "crash_cause": info["crash_cause"], "truncated": bool(trunc and not term),
        "time": float(info["time"]), "reward": total, "steps": steps,
        "straight_distance": straight, "path_length": path,
        "max_deviation": float(info["max_deviation"]), "max_speed": float(info["max_speed"]),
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
        with open(args.json, "w") as f:
            json.dump(res, f, indent=1)
    return res


if __name__ == "__main__":
    main()

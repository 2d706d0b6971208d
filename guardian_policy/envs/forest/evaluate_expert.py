"""Evaluate :class:`~guardian_policy.envs.forest.expert.ForestExpert` on held-out forests.

    python -m guardian_policy.envs.forest.evaluate_expert --seeds 20 --first-seed 0

Flies every start point (0-3) of forests ``first_seed .. first_seed + seeds - 1``
(default 0..19, the held-out evaluation seeds; the expert was tuned on seeds >= 10_000),
the paper's protocol of four starts around the chair. Reports the success and crash
rates, crash causes, time to the chair and path figures. The expert reads ``info`` only,
so the image is rendered at a tiny size (``--resolution 18 32``) to save time: the
flights do not depend on the resolution.

``--in-view`` flies the expert knowing only the trees the camera has shown it
(:class:`InViewExpert`: within ``--view-range`` m and the camera's horizontal field of view,
remembered ``--memory`` s), and with ``--hide-chair`` the chair as well: the bound of a
guardian that sees the forest through that camera and remembers it that long.
"""

from __future__ import annotations

import argparse
import collections
import math
import time
from typing import Any

import numpy as np
from tqdm import tqdm

from guardian_policy.envs.forest.expert import ForestExpert
from guardian_policy.envs.forest.forest_target import ForestTargetEnv
from guardian_policy.pilots.flight import Transition, fly
from guardian_policy.utils.files import write_json

CHAIR_RADIUS = 0.3
"""m: the chair's half width, as the in-view test sees it."""


class InViewExpert:
    """A pilot that knows only what the camera has shown it: the trees, and the chair.

    On each step a tree (a row of ``info["obstacles"]``) is shown when its axis lies within
    ``view_range`` m of the drone and its trunk (``extent`` wide) overlaps the camera's
    horizontal field of view ``fov_deg`` about the drone's yaw (the gimbal turns with it;
    occlusion is not modelled, so this is an upper bound); a tree shown within the last
    ``memory_s`` s stays known. The base pilot reads ``info`` with the other rows removed
    (``obstacles_num`` counts those kept, nearest first). With ``hide_chair`` the chair is
    known the same way (shown when within ``fov_deg``, remembered ``memory_s``); while it is
    unknown the pilot searches for it as a person at the sticks would: it stops, holds
    the base pilot's ``altitude`` and turns at full yaw rate towards the side it last saw
    the chair on.

    Args:
        base: a pilot reading ``info["obstacles"]`` (:class:`ForestExpert`).
        fov_deg: the camera's horizontal field of view (the env's ``fov_deg``, default 90).
        view_range: the farthest a tree is resolved (m); inf: any distance.
        memory_s: how long a tree (or the chair) that left the view stays known (s); 0: the
            view alone.
        dt: the control period (s) (the env's ``dt``).
        hide_chair: the chair too is known only once shown.
    """

    def __init__(self, base: Any, fov_deg: float = 90.0, view_range: float = float("inf"),
                 memory_s: float = 0.0, dt: float = 0.1, hide_chair: bool = False) -> None:
        if not 0.0 < fov_deg <= 360.0:
            raise ValueError(f"fov_deg must be in (0, 360]. Got {fov_deg}.")
        if not view_range > 0:
            raise ValueError(f"view_range must be a positive distance (m). Got {view_range}.")
        if not (memory_s >= 0 and dt > 0):
            raise ValueError(f"memory_s must be >= 0 and dt > 0. Got memory_s={memory_s}, dt={dt}.")
        self.base, self.half_fov = base, np.radians(fov_deg) / 2
        # steps a tree stays known after the last one that showed it (0.3 s / 0.1 s is 3, not 2.99..)
        self.view_range, self.memory_steps = float(view_range), math.floor(memory_s / dt + 1e-9)
        self.hide_chair = bool(hide_chair)
        self._forget()

    def reset(self, seed: int | None = None) -> None:
        self.base.reset(seed)
        self._forget()

    def _forget(self) -> None:
        self._last_seen: dict[tuple[float, float], int] = {}
        self._step = 0
        self._chair_seen, self._chair_left = -math.inf, True  # the step it was last shown; on the left?

    def _in_view(self, xy: np.ndarray, radius: np.ndarray, info: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """``(shown (K,) bool, left (K,) bool)`` of discs at ``xy`` (K, 2) of ``radius`` (K,) m."""
        rel = xy - np.asarray(info["position"])[:2]
        dist = np.hypot(rel[:, 0], rel[:, 1])
        yaw = float(info["attitude"][2])
        fwd = rel[:, 0] * np.cos(yaw) + rel[:, 1] * np.sin(yaw)
        left = rel[:, 1] * np.cos(yaw) - rel[:, 0] * np.sin(yaw)
        off = np.abs(np.arctan2(left, fwd))  # from the boresight
        # a disc this near or nearer fills the view whatever its bearing
        half_width = np.arcsin(np.minimum(radius / np.maximum(dist, 1e-9), 1.0))
        return (dist <= self.view_range) & (off <= self.half_fov + half_width), left > 0

    def shown(self, info: dict[str, Any]) -> np.ndarray:
        """(n,) bool over the used rows of ``info["obstacles"]``: in view on this step."""
        rows = np.asarray(info["obstacles"])[: int(info["obstacles_num"])]
        return self._in_view(rows[:, :2], rows[:, 2], info)[0]

    def act(self, observation: Any, info: dict[str, Any]) -> np.ndarray:
        rows = np.asarray(info["obstacles"])
        n = int(info["obstacles_num"])
        for (x, y), seen in zip(rows[:n, :2].tolist(), self.shown(info).tolist(), strict=True):
            if seen:
                self._last_seen[(x, y)] = self._step
        keep = [i for i, (x, y) in enumerate(rows[:n, :2].tolist())
                if self._step - self._last_seen.get((x, y), -np.inf) <= self.memory_steps]
        known = np.zeros_like(rows)
        known[: len(keep)] = rows[keep]
        if self.hide_chair:
            chair = np.asarray(info["target_position"], dtype=np.float64)[None, :2]
            seen, left = self._in_view(chair, np.array([CHAIR_RADIUS]), info)
            if seen[0]:
                self._chair_seen, self._chair_left = self._step, bool(left[0])
        self._step += 1
        if self.hide_chair and self._step - 1 - self._chair_seen > self.memory_steps:
            return self._search(info)
        return self.base.act(observation, {**info, "obstacles": known, "obstacles_num": len(keep)})

    def _search(self, info: dict[str, Any]) -> np.ndarray:
        """Stop, hold the altitude and turn towards the side the chair was last seen on."""
        altitude, scale = getattr(self.base, "altitude", 1.8), getattr(self.base, "max_speed", (3.0, 1.5, 1.5))
        up = 1.2 * (altitude - float(info["position"][2])) / float(scale[2])
        yaw_rate_right = -1.0 if self._chair_left else 1.0
        return np.clip(np.array([0.0, 0.0, up, yaw_rate_right]), -1.0, 1.0).astype(np.float32)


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
             progress: bool = True, in_view: dict[str, Any] | None = None,
             **expert_kwargs: Any) -> dict[str, Any]:
    """Fly the expert from ``starts`` of ``seeds`` consecutive forests; summary figures.

    ``in_view``: :class:`InViewExpert`'s ``view_range``, ``memory_s`` and ``hide_chair``
    (the expert then knows only what the camera has shown it); None: every tree near the
    drone, and the chair.

    Returns:
        dict with ``success_rate``, ``crash_rate``, ``timeout_rate``, ``crash_causes``
        (cause -> count), ``mean_time_success`` (s), ``mean_path_ratio`` (path length /
        straight distance over successes), ``flights`` and ``per_flight`` records.
    """
    if seeds < 1:
        raise ValueError(f"seeds must be a positive integer. Got {seeds}.")
    env = ForestTargetEnv(resolution=resolution, season=season)
    expert: Any = ForestExpert(**expert_kwargs)
    if in_view is not None:
        expert = InViewExpert(expert, fov_deg=env.fov_deg[0], dt=env.dt, **in_view)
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
        "in_view": in_view,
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
    ap.add_argument("--in-view", action="store_true",
                    help="the expert knows only the trees the camera has shown it")
    ap.add_argument("--view-range", type=float, default=float("inf"),
                    help="with --in-view: the farthest tree resolved (m; default any)")
    ap.add_argument("--memory", type=float, default=0.0,
                    help="with --in-view: seconds a tree that left the view stays known (default 0)")
    ap.add_argument("--hide-chair", action="store_true",
                    help="with --in-view: the chair too is known only once shown")
    ap.add_argument("--json", default=None, help="also write the figures to this file")
    ap.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    args = ap.parse_args(argv)
    res = evaluate(args.seeds, args.first_seed, season=args.season,
                   resolution=tuple(args.resolution), progress=not args.no_progress,
                   in_view=({"view_range": args.view_range, "memory_s": args.memory, "hide_chair": args.hide_chair}
                            if args.in_view else None))
    print(f"seeds {res['seeds'][0]}..{res['seeds'][1]} x starts {res['starts']}: "
          f"{res['flights']} flights" + (f", in view {res['in_view']}" if args.in_view else ""))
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

"""Fly pilots in an environment and collect per-episode figures (used by the demo and tests).

Episodes run in worker processes when ``workers > 1``: each episode depends only on its
(pilot, seed), so the results do not depend on the number of workers.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import gymnasium as gym
from tqdm import tqdm

from guardian_policy.pilots import make_pilot
from guardian_policy.pilots.flight import fly


@dataclass
class EpisodeResult:
    """What one flight produced: the common figures, then the ones its env reports
    (None where it does not: CanyonRun has waypoints and distance, ForestTarget success)."""

    pilot: str
    seed: int
    reward: float
    steps: int
    crash: bool
    crash_cause: str
    distracted_fraction: float
    waypoints_caught: int | None = None
    waypoints_total: int | None = None
    distance: float | None = None
    success: bool | None = None


def fly_episode(env_id: str, pilot_name: str, seed: int, env_kwargs: dict | None = None,
                trace: bool = False) -> tuple[EpisodeResult, dict | None]:
    """One flight of ``pilot_name`` on world ``seed``; with ``trace`` also per-step arrays."""
    import guardian_policy.envs  # noqa: F401 (registers the envs in worker processes)
    env = gym.make(env_id, **(env_kwargs or {}))
    try:
        record, log = fly(make_pilot(pilot_name, env), env, seed, trace=trace)
    finally:
        env.close()
    result = EpisodeResult(pilot_name, record["seed"], record["reward"], record["steps"], record["crash"],
                           record["crash_cause"], record["distracted_fraction"],
                           waypoints_caught=record.get("caught"), waypoints_total=record.get("total"),
                           distance=record.get("distance"), success=record.get("success"))
    return result, log


def _job(args: tuple) -> dict:
    return asdict(fly_episode(*args)[0])


def fly_many(env_id: str, pilots: Sequence[str], seeds: Sequence[int], *, workers: int = 1,
             env_kwargs: dict | None = None, progress: bool = True) -> list[EpisodeResult]:
    """Every pilot on every seed; ``workers`` processes; a tqdm bar with crashes so far."""
    jobs = [(env_id, p, int(s), env_kwargs) for p in pilots for s in seeds]
    results: list[EpisodeResult] = []
    bar = tqdm(total=len(jobs), desc="flights", unit="ep", disable=not progress)
    crashes = 0

    def collect(row: dict) -> None:
        nonlocal crashes
        results.append(EpisodeResult(**row))
        crashes += row["crash"]
        bar.set_postfix(crashes=crashes)
        bar.update()

    if workers <= 1:
        for job in jobs:
            collect(_job(job))
    else:
        with mp.get_context("spawn").Pool(workers) as pool:
            for row in pool.imap_unordered(_job, jobs):
                collect(row)
    bar.close()
    order = {(p, int(s)): i for i, (_, p, s, _) in enumerate(jobs)}
    return sorted(results, key=lambda r: order[(r.pilot, r.seed)])

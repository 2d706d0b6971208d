"""Timing helpers shared by the benchmarks: interleaved repeats, median per call."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any


def time_calls(
    fns: dict[str, Callable[[], object]], *, repeats: int = 7, min_time: float = 0.05, warmup: int = 2
) -> dict[str, float]:
    """Median seconds per call of each function, measured side by side.

    The functions are run in turn within every repeat, so drift of a shared machine hits
    them alike and their ratios stay meaningful.
    """
    for fn in fns.values():
        for _ in range(warmup):
            fn()
    # calls per repeat so that one repeat of each lasts about min_time
    counts = {}
    for name, fn in fns.items():
        start = time.perf_counter()
        fn()
        once = max(time.perf_counter() - start, 1e-7)
        counts[name] = max(1, int(min_time / once))
    samples: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            n = counts[name]
            start = time.perf_counter()
            for _ in range(n):
                fn()
            samples[name].append((time.perf_counter() - start) / n)
    return {name: statistics.median(s) for name, s in samples.items()}


def median_range(values: list[float], fmt: str) -> str:
    """``"median (min-max)"`` of ``values``, each formatted with ``fmt`` (rounds of a bench)."""
    return (f"{format(statistics.median(values), fmt)} "
            f"({format(min(values), fmt)}-{format(max(values), fmt)})")


def format_table(rows: list[dict], columns: list[str]) -> str:
    """Plain-text table of ``rows`` with the given ``columns``."""
    cells = [[str(r.get(c, "")) for c in columns] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(columns)]
    line = "  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True))
    sep = "  ".join("-" * w for w in widths)
    body = ["  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)) for row in cells]
    return "\n".join([line, sep, *body])


def time_expert_steps(env: Any, expert: Any, obs: Any, info: dict, steps: int, keys: tuple[str, ...],
                      next_episode: Callable[[int], tuple[Any, dict]]) -> dict[str, float]:
    """Time ``env.step`` alone while ``expert`` flies ``steps`` control steps.

    The expert acts outside the timed region; when an episode ends, ``next_episode(k)``
    (k = 1, 2, ...) resets env and expert and returns the new ``(obs, info)``; resets stay out
    of the figures, and the env's split timers ``env.timing[key]`` for ``keys`` are zeroed at
    the start and carried across resets (``keys=()``: an env without split timers).

    Returns:
        ``steps``, ``episodes``, ``wall_s`` and ``cpu_s`` (this thread's CPU time) of the steps,
        and each key's accumulated seconds.
    """
    for key in keys:
        env.timing[key] = 0.0
    t_step = cpu_step = 0.0
    n, episodes = 0, 1
    while n < steps:
        action = expert.act(obs, info)
        t, c = time.perf_counter(), time.thread_time()
        obs, _, term, trunc, info = env.step(action)
        t_step += time.perf_counter() - t
        cpu_step += time.thread_time() - c
        n += 1
        if term or trunc:
            kept = {key: env.timing[key] for key in keys}
            obs, info = next_episode(episodes)
            for key, value in kept.items():
                env.timing[key] = value
            episodes += 1
    return {"steps": n, "episodes": episodes, "wall_s": t_step, "cpu_s": cpu_step,
            **{key: env.timing[key] for key in keys}}

"""Environment benchmarks: ``guardian-policy bench env canyon``.

    .venv/bin/python -m guardian_policy.bench.env canyon --steps 5000

Measures, in this one process: env steps per second (``env.step`` only, the pilot's own
time excluded), the split of a step between the flight dynamics (JSBSim and the control
laws), the ray casting of the observation and the rest (world queries, rewards, info),
and the cost of ``reset`` (world generation, meshes, Embree scene, a fresh JSBSim and one
second of trimming flight). The scripted expert flies, so episodes last as they would.
Steps per second are given in wall-clock time and in this thread's CPU time; on a
machine shared with other jobs the second is the fairer per-core figure.

Any other registered env (``guardian-policy bench env ID``, ``ID`` a gymnasium id with an
:class:`~guardian_policy.envs.EnvSpec`, ``module:id`` for a user's env whose module
``GUARDIAN_POLICY_ENV_MODULES`` lists) is timed the same way with its EnvSpec's expert
flying: steps and resets per second, wall clock and CPU, with no split.

``--ray-foveation 0 0.6`` times CanyonRun on each ray grid in turn in the same process
(0: the evenly spaced grid; ``k > 0``: the env's foveated grid ``ray_foveation=k``), one
table each.

``--batch 1 8 50`` adds the batched CanyonRun (:mod:`guardian_policy.envs.canyon.vector`):
aircraft-steps per CPU-second of ``vec.step`` for each ``N`` beside the single env's
``env.step``, in interleaved rounds of the same process (ranges over the rounds), with
the autoresets' time left out as the single env's resets are; with one ``--ray-foveation``
grid, on that grid.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np

from guardian_policy.bench.timing import format_table, median_range, time_expert_steps
from guardian_policy.envs.canyon.canyon_run import CanyonRunEnv
from guardian_policy.envs.canyon.expert import CanyonExpert
from guardian_policy.envs.canyon.spec import IMAGE_KEY as CANYON_IMAGE_KEY
from guardian_policy.envs.canyon.vector import CanyonVectorEnv
from guardian_policy.pilots import make_expert
from guardian_policy.utils.env_ids import check_env_id

ENVS = ("canyon",)
"""Envs with a detailed benchmark; any other registered gymnasium id gets the generic one."""


def bench_canyon(steps: int = 5000, seed: int = 0, control_rate: float = 20.0,
                 mode: str = "regular", resets: int = 5, ray_foveation: float = 0.0) -> dict[str, Any]:
    """Benchmark CanyonRun (on the ray grid ``ray_foveation``, the env's argument); returns
    the figures printed by :func:`main`."""
    if steps < 1 or resets < 1:
        raise ValueError(f"steps and resets must be positive. Got steps={steps}, "
                         f"resets={resets}.")
    env = CanyonRunEnv(mode=mode, control_rate=control_rate, ray_foveation=ray_foveation)
    expert = CanyonExpert(rate_hz=control_rate)
    # Reset cost, first reset excluded (imports, first Embree device).
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for k in range(resets):
        env.reset(seed=seed + 1 + k)
    reset_ms = (time.perf_counter() - t0) / resets * 1e3

    obs, info = env.reset(seed=seed)
    expert.reset()

    def next_episode(k: int):
        reset = env.reset(seed=seed + k)
        expert.reset()
        return reset

    t = time_expert_steps(env, expert, obs, info, steps, ("fdm", "raycast"), next_episode)
    n, episodes, t_step, cpu_step = t["steps"], t["episodes"], t["wall_s"], t["cpu_s"]
    env.close()
    fdm_us = t["fdm"] / n * 1e6
    ray_us = t["raycast"] / n * 1e6
    step_us = t_step / n * 1e6
    return {
        "env": "canyon", "mode": mode, "control_rate_hz": control_rate, "steps": n,
        "episodes": episodes, "steps_per_s": 1e6 / step_us, "step_us": step_us,
        # CPU time of this thread: what a core does when other jobs share the machine.
        "steps_per_cpu_s": n / cpu_step, "step_cpu_us": cpu_step / n * 1e6,
        "fdm_us": fdm_us, "raycast_us": ray_us, "rest_us": step_us - fdm_us - ray_us,
        "fdm_steps_per_control_step": env.aircraft.n_sub, "reset_ms": reset_ms,
        "rays": env.caster.rows * env.caster.cols, "ray_foveation": float(ray_foveation),
    }


def bench_registered(env_id: str, steps: int = 2000, seed: int = 0, resets: int = 5) -> dict[str, Any]:
    """Benchmark any env with an EnvSpec (``module:id`` allowed) while its expert flies:
    ``env.step`` and ``env.reset`` per second, wall clock and this thread's CPU.

    Raises:
        ValueError: non-positive ``steps`` or ``resets``; an id that is not trusted or has no
            EnvSpec, or an EnvSpec without an expert (the message names it).
    """
    if steps < 1 or resets < 1:
        raise ValueError(f"steps and resets must be positive. Got steps={steps}, resets={resets}.")
    env = gym.make(check_env_id(env_id, name="env"))
    expert = make_expert(env)
    env.reset(seed=seed)  # the first reset (imports, renderer contexts) is not timed
    t0, c0 = time.perf_counter(), time.thread_time()
    for k in range(resets):
        env.reset(seed=seed + 1 + k)
    reset_wall, reset_cpu = time.perf_counter() - t0, time.thread_time() - c0
    obs, info = env.reset(seed=seed)
    expert.reset(seed)

    def next_episode(k: int) -> tuple[Any, dict]:
        reset = env.reset(seed=seed + resets + k)
        expert.reset(seed + resets + k)
        return reset

    t = time_expert_steps(env, expert, obs, info, steps, (), next_episode)
    n, episodes, wall, cpu = t["steps"], t["episodes"], t["wall_s"], t["cpu_s"]
    env.close()
    return {"env": env_id, "steps": n, "episodes": episodes, "steps_per_s": n / wall,
            "steps_per_cpu_s": n / cpu, "step_us": wall / n * 1e6, "step_cpu_us": cpu / n * 1e6,
            "reset_ms": reset_wall / resets * 1e3, "reset_cpu_ms": reset_cpu / resets * 1e3}


def _kv_table(head: str, rows: list[tuple[str, str]]) -> str:
    """``head``, a rule, then one aligned ``label  value`` line per row."""
    w = max(len(a) for a, _ in rows)
    return "\n".join([head, "-" * len(head)] + [f"{a:<{w}}  {b}" for a, b in rows])


def _registered_table(res: dict[str, Any]) -> str:
    rows = [
        ("steps / s (1 process, wall clock)", f"{res['steps_per_s']:,.0f}"),
        ("steps / CPU-s (this thread's CPU time)", f"{res['steps_per_cpu_s']:,.0f}"),
        ("step (wall clock / CPU)", f"{res['step_us']:.1f} / {res['step_cpu_us']:.1f} us"),
        ("reset (wall clock / CPU)", f"{res['reset_ms']:.1f} / {res['reset_cpu_ms']:.1f} ms"),
        ("steps / episodes", f"{res['steps']} / {res['episodes']}"),
    ]
    return _kv_table(f"{res['env']} (its EnvSpec's expert flying)", rows)


def _single_round(env: Any, expert: Any, seed: int, steps: int) -> float:
    """Steps per CPU-second of ``env.step`` over ``steps`` steps from a fresh seed."""
    obs, info = env.reset(seed=seed)
    expert.reset()
    cpu, n = 0.0, 0
    while n < steps:
        action = expert.act(obs, info)
        c = time.thread_time()
        obs, _, term, trunc, info = env.step(action)
        cpu += time.thread_time() - c
        n += 1
        if term or trunc:
            obs, info = env.reset()
            expert.reset()
    return n / cpu


def _vector_round(vec: Any, experts: list, seed: int, steps: int) -> float:
    """Aircraft-steps per CPU-second of ``vec.step`` (autoresets left out) over at least
    ``steps`` aircraft-steps from fresh seeds."""
    n_env = vec.num_envs
    obs, info = vec.reset(seed=seed)
    for ex in experts:
        ex.reset()
    actions = np.zeros((n_env, 2), dtype=np.float32)
    cpu, n, ended = 0.0, 0, np.zeros(n_env, dtype=bool)
    while n < steps:
        for i, ex in enumerate(experts):
            if ended[i]:
                ex.reset()
            sub = {k: (v[i] if not isinstance(v, dict) else
                       {g: v[g][i] for g in v if not g.startswith("_") and v[f"_{g}"][i]})
                   for k, v in info.items() if not k.startswith("_")}
            actions[i] = ex.act({CANYON_IMAGE_KEY: obs[CANYON_IMAGE_KEY][i], "state": obs["state"][i]}, sub)
        reset_s = vec.timing["reset"]
        c = time.thread_time()
        obs, _, term, trunc, info = vec.step(actions)
        cpu += time.thread_time() - c - (vec.timing["reset"] - reset_s)
        n += int((~ended).sum())
        ended = term | trunc
    return n / cpu


def bench_canyon_batch(batches: tuple[int, ...] = (1, 8, 50), steps: int = 1500, seed: int = 0,
                       control_rate: float = 20.0, mode: str = "regular", rounds: int = 3,
                       ray_foveation: float = 0.0) -> dict[str, Any]:
    """Single CanyonRun against the batched one of each ``N`` in ``batches``, side by side,
    all on the ray grid ``ray_foveation``.

    Returns ``single`` (steps per CPU-s, one per round) and per ``N``: aircraft-steps per
    CPU-s per round and their ratios to the single env's in the same round.
    """
    if steps < 1 or rounds < 1 or not batches or min(batches) < 1:
        raise ValueError(f"steps, rounds and every batch must be positive. Got steps={steps}, "
                         f"rounds={rounds}, batches={batches}.")
    kw = {"mode": mode, "control_rate": control_rate, "ray_foveation": ray_foveation}
    env = CanyonRunEnv(**kw)
    expert = CanyonExpert(rate_hz=control_rate)
    vecs = {n: CanyonVectorEnv(n, **kw) for n in batches}
    experts = {n: [CanyonExpert(rate_hz=control_rate) for _ in range(n)] for n in batches}
    _single_round(env, expert, seed, 50)  # warm-up: imports, first Embree device
    single: list[float] = []
    per_n: dict[int, list[float]] = {n: [] for n in batches}
    for r in range(rounds):
        single.append(_single_round(env, expert, seed + r, steps))
        for n in batches:
            per_n[n].append(_vector_round(vecs[n], experts[n], seed + r, steps))
    env.close()
    for v in vecs.values():
        v.close()
    return {"single": single, "batches": {
        n: {"steps_per_cpu_s": v, "ratio": [a / b for a, b in zip(v, single, strict=True)]}
        for n, v in per_n.items()}}


def _batch_table(res: dict[str, Any]) -> str:
    cols = ["env", "aircraft-steps / CPU-s, median (range)", "vs single, same round"]
    rows = [("single CanyonRunEnv", median_range(res["single"], ",.0f"), "1.00")]
    rows += [(f"CanyonVectorEnv N={n}", median_range(v["steps_per_cpu_s"], ",.0f"), median_range(v["ratio"], ".2f"))
             for n, v in res["batches"].items()]
    return format_table([dict(zip(cols, r, strict=True)) for r in rows], cols)


def _table(res: dict[str, Any]) -> str:
    step = res["step_us"]
    rows = [
        ("steps / s (1 process, wall clock)", f"{res['steps_per_s']:,.0f}"),
        ("steps / CPU-s (this thread's CPU time)", f"{res['steps_per_cpu_s']:,.0f}"),
        ("step (wall clock; split below)", f"{step:.1f} us"),
        (f"  FDM ({res['fdm_steps_per_control_step']} JSBSim steps + laws)",
         f"{res['fdm_us']:.1f} us ({100 * res['fdm_us'] / step:.0f} %)"),
        (f"  ray casting ({res['rays']} rays)",
         f"{res['raycast_us']:.1f} us ({100 * res['raycast_us'] / step:.0f} %)"),
        ("  rest", f"{res['rest_us']:.1f} us ({100 * res['rest_us'] / step:.0f} %)"),
        ("reset", f"{res['reset_ms']:.1f} ms"),
        ("steps / episodes", f"{res['steps']} / {res['episodes']}"),
    ]
    grid = "even ray grid" if res["ray_foveation"] == 0.0 else f"ray_foveation={res['ray_foveation']:g}"
    return _kv_table(f"CanyonRun-v0 ({res['mode']}, {res['control_rate_hz']:g} Hz, {grid})", rows)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run an environment benchmark, print a table, return the figures."""
    ap = argparse.ArgumentParser(prog="guardian-policy bench env",
                                 description="Benchmark an environment in one process.")
    ap.add_argument("env", help=f"which environment: {', '.join(ENVS)}, or a gymnasium id with an EnvSpec "
                                "(module:id for a user's env listed in GUARDIAN_POLICY_ENV_MODULES)")
    ap.add_argument("--steps", type=int, default=5000, help="env steps to time")
    ap.add_argument("--seed", type=int, default=0, help="first world seed")
    ap.add_argument("--control-rate", type=float, default=20.0, help="Hz")
    ap.add_argument("--mode", default="regular", choices=["regular", "narrow", "gaps"])
    ap.add_argument("--resets", type=int, default=5, help="resets to time")
    ap.add_argument("--batch", type=int, nargs="+", default=None, metavar="N",
                    help="also the batched CanyonRun of these sizes (e.g. 1 8 50), side by side")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds of --batch")
    ap.add_argument("--ray-foveation", type=float, nargs="+", default=[0.0], metavar="K",
                    help="CanyonRun's ray grids to time in turn (0: even; default 0)")
    args = ap.parse_args(argv)
    if args.env not in ENVS:
        for name, given in (("--batch", bool(args.batch)), ("--ray-foveation", args.ray_foveation != [0.0])):
            if given:
                ap.error(f"{name} is CanyonRun's (env canyon). Got env {args.env!r}.")
        res = bench_registered(args.env, args.steps, args.seed, args.resets)
        print(_registered_table(res))
        return res
    for k in args.ray_foveation:
        if not 0.0 <= k < 1.0:
            ap.error(f"--ray-foveation must be in [0, 1). Got {k:g}.")
    if args.batch and len(args.ray_foveation) > 1:
        ap.error(f"--batch times one ray grid: give one --ray-foveation with it. Got {args.ray_foveation}.")
    grids = [bench_canyon(args.steps, args.seed, args.control_rate, args.mode, args.resets, k)
             for k in args.ray_foveation]
    print("\n\n".join(_table(g) for g in grids))
    res = grids[0] if len(grids) == 1 else {**grids[0], "grids": grids}
    if args.batch:
        res["batch"] = bench_canyon_batch(tuple(args.batch), args.steps, args.seed,
                                          args.control_rate, args.mode, args.rounds,
                                          args.ray_foveation[0])
        print()
        print(_batch_table(res["batch"]))
    return res


if __name__ == "__main__":
    main()

"""Environment benchmarks: ``guardian-policy bench env canyon``.

    .venv/bin/python -m guardian_policy.bench.env canyon --steps 5000

Measures, in this one process: env steps per second (``env.step`` only, the pilot's own
time excluded), the split of a step between the flight dynamics (JSBSim and the control
laws), the ray casting of the observation and the rest (world queries, rewards, info),
and the cost of ``reset`` (world generation, meshes, Embree scene, a fresh JSBSim and one
second of trimming flight). The scripted expert flies, so episodes last as they would.
Steps per second are given in wall-clock time and in this thread's CPU time; on a
machine shared with other jobs the second is the fairer per-core figure.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

from guardian_policy.bench.timing import time_expert_steps

ENVS = ("canyon",)


def bench_canyon(steps: int = 5000, seed: int = 0, control_rate: float = 20.0,
                 mode: str = "regular", resets: int = 5) -> dict[str, Any]:
    """Benchmark CanyonRun; returns the figures printed by :func:`main`."""
    from guardian_policy.envs.canyon.canyon_run import CanyonRunEnv
    from guardian_policy.envs.canyon.expert import CanyonExpert

    if steps < 1 or resets < 1:
        raise ValueError(f"steps and resets must be positive. Got steps={steps}, "
                         f"resets={resets}.")
    env = CanyonRunEnv(mode=mode, control_rate=control_rate)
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
        "rays": env.caster.rows * env.caster.cols,
    }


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
    w = max(len(a) for a, _ in rows)
    head = f"CanyonRun-v0 ({res['mode']}, {res['control_rate_hz']:g} Hz)"
    return "\n".join([head, "-" * len(head)] + [f"{a:<{w}}  {b}" for a, b in rows])


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run an environment benchmark, print a table, return the figures."""
    ap = argparse.ArgumentParser(prog="guardian-policy bench env",
                                 description="Benchmark an environment in one process.")
    ap.add_argument("env", choices=ENVS, help="which environment")
    ap.add_argument("--steps", type=int, default=5000, help="env steps to time")
    ap.add_argument("--seed", type=int, default=0, help="first world seed")
    ap.add_argument("--control-rate", type=float, default=20.0, help="Hz")
    ap.add_argument("--mode", default="regular", choices=["regular", "narrow", "gaps"])
    ap.add_argument("--resets", type=int, default=5, help="resets to time")
    args = ap.parse_args(argv)
    res = bench_canyon(args.steps, args.seed, args.control_rate, args.mode, args.resets)
    print(_table(res))
    return res


if __name__ == "__main__":
    main()

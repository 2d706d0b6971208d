"""TorchRL collection with the guardian in the loop: one TorchRL env per aircraft against the
batched CanyonRun as one TorchRL env.

``guardian-policy bench collect [--policy NAME] [--batch N ...] [--frames N] [--rounds N]``

Side by side in interleaved rounds of one process, one torch thread, the policy flown
deterministically without saliency (``write_saliency=False``):

=====================  ========================================================================
collector              what is timed
=====================  ========================================================================
single                 TorchRL's ``Collector`` over ``torchrl_env("guardian_policy/CanyonRun-v0")``
                       (``GymEnv``: one aircraft, the policy at batch 1)
batched N              the same ``Collector`` over ``torchrl_env(canyon_vector_env(N, "disabled",
                       infos=False))``: ``N`` aircraft, one tensordict and one policy call at
                       batch ``N`` a step
=====================  ========================================================================

Figures are frames (aircraft-steps) per CPU-second of this process, resets included (the
collector resets the flights that end); each round times at least ``--frames`` frames after
one warm-up batch.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import torch
from torchrl.collectors import Collector

from guardian_policy.bench.timing import format_table, median_range
from guardian_policy.envs import CANYON_RUN_ID, canyon_vector_env, torchrl_env
from guardian_policy.policies import GuardianPolicy

STEPS_PER_SLOT = 25
"""Frames a collected batch holds per aircraft (``frames_per_batch = 25 N``)."""


def _rate(collector: Collector, frames: int) -> float:
    """Frames per CPU-second of at least ``frames`` frames from ``collector``'s iterator."""
    it = iter(collector)
    with torch.no_grad():
        next(it)  # warm-up: first flights, the policy's first calls
        c0, n = time.process_time(), 0
        while n < frames:
            n += next(it).numel()
    return n / (time.process_time() - c0)


def bench_collect(policy: str = "canyon_cfc", batches: tuple[int, ...] = (8, 50), frames: int = 3000,
                  rounds: int = 2, seed: int = 0) -> dict[str, Any]:
    """The single env's collection rate and each batched ``N``'s, side by side.

    Returns:
        ``single`` (frames per CPU-s, one a round) and ``batches``: per ``N`` its rates and their
        ratios to the single env's of the same round.
    """
    if frames < 1 or rounds < 1 or not batches or min(batches) < 1:
        raise ValueError(f"frames, rounds and every batch must be positive. Got frames={frames}, "
                         f"rounds={rounds}, batches={batches}.")
    torch.set_num_threads(1)
    guardian = GuardianPolicy.from_pretrained(policy, write_saliency=False).eval()
    envs = {0: torchrl_env(CANYON_RUN_ID, policy=guardian)}
    envs.update({n: torchrl_env(canyon_vector_env(n, "disabled", infos=False), policy=guardian) for n in batches})
    collectors = {}
    for n, env in envs.items():
        env.set_seed(seed)
        collectors[n] = Collector(env, guardian, frames_per_batch=STEPS_PER_SLOT * max(n, 1), total_frames=-1)
    rates: dict[int, list[float]] = {n: [] for n in envs}
    try:
        for _ in range(rounds):
            for n, collector in collectors.items():
                rates[n].append(_rate(collector, frames))
    finally:
        for collector in collectors.values():
            collector.shutdown()
    single = rates.pop(0)
    return {"policy": policy, "single": single, "batches": {
        n: {"frames_per_cpu_s": v, "ratio": [a / b for a, b in zip(v, single, strict=True)]}
        for n, v in rates.items()}}


def _table(res: dict[str, Any]) -> str:
    cols = ["collector", "frames / CPU-s, median (range)", "vs single, same round"]
    rows = [("single (GymEnv, batch 1)", median_range(res["single"], ",.0f"), "1.00")]
    rows += [(f"batched N={n} (canyon_vector_env)", median_range(v["frames_per_cpu_s"], ",.0f"),
              median_range(v["ratio"], ".2f")) for n, v in res["batches"].items()]
    return format_table([dict(zip(cols, r, strict=True)) for r in rows], cols)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Time the collectors; print the table; return the figures."""
    ap = argparse.ArgumentParser(prog="guardian-policy bench collect", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", default="canyon_cfc", help="shipped policy or folder (default canyon_cfc)")
    ap.add_argument("--batch", type=int, nargs="+", default=[8, 50], metavar="N",
                    help="aircraft of the batched env, each timed (default 8 50)")
    ap.add_argument("--frames", type=int, default=3000, help="frames timed a round and collector (default 3000)")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved rounds (default 2)")
    ap.add_argument("--seed", type=int, default=0, help="first world seed")
    args = ap.parse_args(argv)
    for name in ("frames", "rounds"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be >= 1. Got {getattr(args, name)}.")
    if min(args.batch) < 1:
        ap.error(f"--batch must be >= 1. Got {args.batch}.")
    res = bench_collect(args.policy, tuple(args.batch), args.frames, args.rounds, args.seed)
    print(f"TorchRL collection, {res['policy']} in the loop (no saliency, one thread), CanyonRun")
    print(_table(res))
    return res


if __name__ == "__main__":
    main()

"""Closed-loop fine-tuning's two rates: frames collected and frames optimized per second.

``guardian-policy bench finetune [RECIPE] [--batches N] [--num-envs N] [--collectors KIND ...]
[--frames N]``

With the recipe's learner (by default ``FinetuneConfig()``, which is
``recipes/finetune_canyon_cfc.yaml``: the shipped ``canyon_cfc`` as a stochastic actor, the
privileged critic), side by side in one run:

==================  ==========================================================================
figure              what is timed
==================  ==========================================================================
env alone           the collector's slots, labelled by the teacher, stepped with its action, no
                    policy (the slots' own cost: the env, the label, the privileged state)
collected           TorchRL's ``Collector`` with the actor in the loop over the recipe's slots,
                    for each ``--collectors`` kind (labelled only where the recipe's teacher
                    term is on): ``parallel`` (a ``ParallelEnv`` worker per slot), ``serial``
                    (a ``SerialEnv`` of them in this process), ``vectorized`` (one
                    ``SyncVectorEnv`` of all slots under ``GymWrapper``, this process),
                    ``vectorized-parallel`` (``collect.workers`` processes of such a vector
                    env); default the recipe's
optimized           one PPO epoch of the iteration's sequences (GAE excluded): minibatch
                    loss in recurrent mode, the recipe's guidance terms, backward, Adam step
==================  ==========================================================================

Frames per second are wall-clock over all slots, and per CPU-second of this process and
its worker processes together (the per-core figure); the learner runs one torch thread.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from typing import Any

import psutil
import torch
from torchrl.collectors import Collector

from guardian_policy.bench.timing import format_table
from guardian_policy.training.finetune import (
    as_slots,
    build_collector_env,
    build_learner,
    fill_buffer,
    ppo_epochs,
)
from guardian_policy.training.finetune_config import FinetuneConfig, parse_finetune_config
from guardian_policy.training.finetune_env import TEACHER_KEY

#: collector kind -> (collect.parallel, collect.vectorized)
COLLECTORS = {"parallel": (True, False), "serial": (False, False), "vectorized": (False, True),
              "vectorized-parallel": (True, True)}


def _kind(cfg: FinetuneConfig) -> str:
    return next(k for k, v in COLLECTORS.items() if v == (cfg.collect.parallel, cfg.collect.vectorized))


def _with_kind(cfg: FinetuneConfig, kind: str) -> FinetuneConfig:
    parallel, vectorized = COLLECTORS[kind]
    collect = dataclasses.replace(cfg.collect, vectorized=vectorized, parallel=parallel)
    return dataclasses.replace(cfg, collect=collect)


def _cpu_s() -> float:
    """CPU seconds of this process and its live children (the ``ParallelEnv`` workers)."""
    me = psutil.Process()
    total = sum(me.cpu_times()[:2])
    for child in me.children(recursive=True):
        try:
            total += sum(child.cpu_times()[:2])
        except psutil.NoSuchProcess:  # a worker that has just exited
            pass
    return total


def _env_alone(env: Any, frames: int) -> float:
    """Frames/s of ``env`` stepped with the teacher's label as the action."""
    td = env.reset()
    t0 = time.perf_counter()
    done = 0
    while done < frames:
        td["action"] = td[TEACHER_KEY]
        _, td = env.step_and_maybe_reset(td)
        done += td.batch_size.numel()
    return done / (time.perf_counter() - t0)


def _collected(cfg: FinetuneConfig, learner: Any, batches: int) -> tuple[float, float, Any]:
    """Wall-clock frames/s and frames per CPU-s of ``batches`` collected batches (after one
    warm-up batch), and the last batch."""
    env = build_collector_env(cfg, learner.guardian)
    try:
        collector = Collector(env, learner.actor, frames_per_batch=cfg.collect.frames_per_batch, total_frames=-1)
        it = iter(collector)
        with torch.no_grad():
            data = next(it)  # warm-up: the workers' first flights and caches
            t0, c0 = time.perf_counter(), _cpu_s()
            for _ in range(batches):
                data = as_slots(next(it), cfg.collect.num_envs)
            wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
        collector.shutdown()
    finally:
        if not env.is_closed:
            env.close()
    frames = batches * data.numel()
    return frames / wall, frames / cpu, data


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Time collection and optimization; print the table; return the figures."""
    ap = argparse.ArgumentParser(prog="guardian-policy bench finetune", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recipe", nargs="?", default=None,
                    help="fine-tuning recipe (default: FinetuneConfig's defaults, which are "
                         "recipes/finetune_canyon_cfc.yaml's)")
    ap.add_argument("--batches", type=int, default=3, help="collected batches timed, after one warm-up (default 3)")
    ap.add_argument("--num-envs", type=int, default=None, help="slots (default: the recipe's collect.num_envs)")
    ap.add_argument("--collectors", nargs="+", choices=COLLECTORS, default=None, metavar="KIND",
                    help=f"collectors to time in turn, of {', '.join(COLLECTORS)} (default: the recipe's)")
    ap.add_argument("--serial", action="store_true", help="the same as --collectors serial")
    ap.add_argument("--frames", type=int, default=None,
                    help="frames a batch (default: the recipe's collect.frames_per_batch)")
    args = ap.parse_args(argv)
    if args.batches < 1:
        ap.error(f"--batches must be >= 1. Got {args.batches}.")
    if args.serial and args.collectors:
        ap.error("give --serial or --collectors, not both.")
    overrides = [] if args.num_envs is None else [f"--collect.num_envs={args.num_envs}"]
    if args.frames is not None:
        overrides.append(f"--collect.frames_per_batch={args.frames}")
    cfg = parse_finetune_config([*([args.recipe] if args.recipe else []), *overrides])
    kinds = ["serial"] if args.serial else list(dict.fromkeys(args.collectors or [_kind(cfg)]))
    torch.set_num_threads(1)
    learner = build_learner(cfg)
    labelled = build_collector_env(_with_kind(cfg, kinds[0]), learner.guardian, with_teacher=True)
    try:
        with torch.no_grad():
            alone = _env_alone(labelled, cfg.collect.frames_per_batch * args.batches)
    finally:
        labelled.close()
    collected: dict[str, dict[str, float]] = {}
    for kind in kinds:
        wall, per_cpu, data = _collected(_with_kind(cfg, kind), learner, args.batches)
        collected[kind] = {"frames_per_s": wall, "frames_per_cpu_s": per_cpu}
    with torch.no_grad():
        learner.advantage(data)
    fill_buffer(learner.buffer, data, cfg.ppo.sequence_length)
    t0 = time.perf_counter()
    ppo_epochs(learner.loss_module, learner.actor, learner.buffer, learner.optimizer, epochs=1,
               max_grad_norm=cfg.ppo.max_grad_norm, train_actor=True, teacher_weight=cfg.teacher.weight,
               teacher_kind=cfg.teacher.loss, anchor=learner.anchor(cfg))
    optimized = data.numel() / (time.perf_counter() - t0)
    first = collected[kinds[0]]["frames_per_s"]
    out = {"num_envs": cfg.collect.num_envs, "collectors": kinds,
           "frames_per_batch": cfg.collect.frames_per_batch, "env_alone_frames_per_s": alone,
           "collected": collected, "collected_frames_per_s": first,
           "optimized_frames_per_s": optimized, "collection_overhead": alone / first}
    print(f"Fine-tuning rates ({cfg.init_from}, {cfg.collect.num_envs} slots, "
          f"{cfg.collect.frames_per_batch} frames a batch)")
    rows = [{"figure": f"env alone ({kinds[0]} slots, teacher's action)", "frames_per_s": f"{alone:.0f}"}]
    rows += [{"figure": f"collected, {kind} (actor in the loop)", "frames_per_s": f"{v['frames_per_s']:.0f}",
              "frames_per_cpu_s": f"{v['frames_per_cpu_s']:.0f}"} for kind, v in collected.items()]
    rows.append({"figure": "optimized (one PPO epoch)", "frames_per_s": f"{optimized:.0f}"})
    print(format_table(rows, ["figure", "frames_per_s", "frames_per_cpu_s"]))
    return out


if __name__ == "__main__":
    main()

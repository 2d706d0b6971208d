"""Closed-loop fine-tuning's two rates: frames collected and frames optimized per second.

``guardian-policy bench finetune [RECIPE] [--batches N] [--num-envs N] [--serial] [--frames N]``

With the recipe's learner (by default ``FinetuneConfig()``, which is
``recipes/finetune_canyon_cfc.yaml``: the shipped ``canyon_cfc`` as a stochastic actor, the
privileged critic), side by side in one run:

==================  ==========================================================================
figure              what is timed
==================  ==========================================================================
env alone           the collector's slots, labelled by the teacher, stepped with its action, no
                    policy (the slots' own cost: the env, the label, the privileged state)
collected           TorchRL's ``Collector`` with the actor in the loop over the recipe's slots
                    (``ParallelEnv`` workers, or ``SerialEnv`` with ``--serial``; labelled
                    only where the recipe's teacher term is on)
optimized           one PPO epoch of the iteration's sequences (GAE excluded): minibatch
                    loss in recurrent mode, the recipe's guidance terms, backward, Adam step
==================  ==========================================================================

Frames per second are wall-clock over all slots; the learner runs one torch thread.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import torch
from torchrl.collectors import Collector

from guardian_policy.bench.timing import format_table
from guardian_policy.training.finetune import (
    build_collector_env,
    build_learner,
    fill_buffer,
    ppo_epochs,
)
from guardian_policy.training.finetune_config import parse_finetune_config
from guardian_policy.training.finetune_env import TEACHER_KEY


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


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Time collection and optimization; print the table; return the figures."""
    ap = argparse.ArgumentParser(prog="guardian-policy bench finetune", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recipe", nargs="?", default=None,
                    help="fine-tuning recipe (default: FinetuneConfig's defaults, which are "
                         "recipes/finetune_canyon_cfc.yaml's)")
    ap.add_argument("--batches", type=int, default=3, help="collected batches timed, after one warm-up (default 3)")
    ap.add_argument("--num-envs", type=int, default=None, help="slots (default: the recipe's collect.num_envs)")
    ap.add_argument("--serial", action="store_true", help="all slots in this process (SerialEnv)")
    ap.add_argument("--frames", type=int, default=None,
                    help="frames a batch (default: the recipe's collect.frames_per_batch)")
    args = ap.parse_args(argv)
    if args.batches < 1:
        ap.error(f"--batches must be >= 1. Got {args.batches}.")
    overrides = [] if args.num_envs is None else [f"--collect.num_envs={args.num_envs}"]
    if args.serial:
        overrides.append("--collect.parallel=false")
    if args.frames is not None:
        overrides.append(f"--collect.frames_per_batch={args.frames}")
    cfg = parse_finetune_config([*([args.recipe] if args.recipe else []), *overrides])
    torch.set_num_threads(1)
    learner = build_learner(cfg)
    labelled = build_collector_env(cfg, learner.guardian, with_teacher=True)
    try:
        with torch.no_grad():
            alone = _env_alone(labelled, cfg.collect.frames_per_batch * args.batches)
    finally:
        labelled.close()
    env = build_collector_env(cfg, learner.guardian)
    try:
        collector = Collector(env, learner.actor, frames_per_batch=cfg.collect.frames_per_batch, total_frames=-1)
        batches = iter(collector)
        with torch.no_grad():
            data = next(batches)  # warm-up: the workers' first flights and caches
            t0 = time.perf_counter()
            for _ in range(args.batches):
                data = next(batches)
            collected = args.batches * data.numel() / (time.perf_counter() - t0)
            learner.advantage(data)
        fill_buffer(learner.buffer, data, cfg.ppo.sequence_length)
        t0 = time.perf_counter()
        ppo_epochs(learner.loss_module, learner.actor, learner.buffer, learner.optimizer, epochs=1,
                   max_grad_norm=cfg.ppo.max_grad_norm, train_actor=True, teacher_weight=cfg.teacher.weight,
                   teacher_kind=cfg.teacher.loss, anchor=learner.anchor(cfg))
        optimized = data.numel() / (time.perf_counter() - t0)
        collector.shutdown()
    finally:
        if not env.is_closed:
            env.close()
    out = {"num_envs": cfg.collect.num_envs, "parallel": cfg.collect.parallel,
           "frames_per_batch": cfg.collect.frames_per_batch, "env_alone_frames_per_s": alone,
           "collected_frames_per_s": collected, "optimized_frames_per_s": optimized,
           "collection_overhead": alone / collected}
    print(f"Fine-tuning rates ({cfg.init_from}, {cfg.collect.num_envs} slots, "
          f"{'ParallelEnv' if cfg.collect.parallel else 'SerialEnv'}, {cfg.collect.frames_per_batch} frames a batch)")
    print(format_table([{"figure": "env alone", "frames_per_s": f"{alone:.0f}"},
                        {"figure": "collected (actor in the loop)", "frames_per_s": f"{collected:.0f}"},
                        {"figure": "optimized (one PPO epoch)", "frames_per_s": f"{optimized:.0f}"}],
                       ["figure", "frames_per_s"]))
    return out


if __name__ == "__main__":
    main()

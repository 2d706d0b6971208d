"""Benchmark: training throughput of the CfC guardian and the LSTM baseline, side by side.

    guardian-policy bench train [--batch 32] [--seq-len 32] [--data datasets/canyon_expert_small]
    python -m guardian_policy.bench.train --batch 32 --seq-len 32

Measures, with the same batch (B sequences of T frames) and the same canyon preset:

- ``cfc`` / ``lstm``: one behaviour-cloning step of the trainer (augmentation, forward in
  recurrent mode, masked MSE, backward, gradient clipping, AdamW) on a fixed batch;
- ``loader``: batches per second out of the trainer's DataLoader (``SequenceDataset`` +
  the step-indexed sampler) over the dataset, with the given worker count.

``samples/s`` counts sequences (windows of T frames); ``frames/s`` = samples/s x T. The
loader keeps the trainer busy when its samples/s exceed the training step's.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

import torch

from guardian_policy.bench.timing import format_table, time_calls
from guardian_policy.data.loading import SequenceDataset, load_frames
from guardian_policy.policies import GuardianConfig, GuardianPolicy
from guardian_policy.training.augment import augment_images
from guardian_policy.training.config import AugmentConfig
from guardian_policy.training.loop import BehaviourCloning, loss_mask
from guardian_policy.training.sampling import StepBatchSampler


def _step_fn(head: str, batch: dict[str, Any]):
    torch.manual_seed(0)
    policy = GuardianPolicy(GuardianConfig(head=head), write_saliency=False)
    model = BehaviourCloning(policy)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    aug, gen = AugmentConfig(), torch.Generator().manual_seed(0)
    mask = loss_mask(batch, 4)

    def step() -> None:
        obs = augment_images(batch["observation"], aug, gen)
        loss = policy.action_loss(model(obs, batch["is_init"][..., 0])[0], batch["action"], mask)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()

    return step


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the benchmark, print a table and return the figures."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=32, help="sequences per step (B)")
    ap.add_argument("--seq-len", type=int, default=32, help="frames per sequence (T)")
    ap.add_argument("--data", default="datasets/canyon_expert_small",
                    help="LeRobot dataset root (default: the repository's small dataset, "
                         "relative to the current folder)")
    ap.add_argument("--workers", type=int, default=0, help="DataLoader workers")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: all cores)")
    ap.add_argument("--repeats", type=int, default=5, help="timing repeats")
    args = ap.parse_args(argv)
    for name in ("batch", "seq_len", "repeats"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be a positive integer. Got {getattr(args, name)}.")
    # the default dataset ships with the repository, not the package: say so, not a stack trace
    if not Path(args.data).is_dir():
        raise FileNotFoundError(
            f"--data: dataset folder {args.data} does not exist (the default is the repository's "
            "datasets/canyon_expert_small: run from the repository root, or pass --data DIR)."
        )
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    torch.set_num_threads(args.threads or os.cpu_count() or 1)
    t0 = time.perf_counter()
    frames = load_frames(args.data)
    load_s = time.perf_counter() - t0
    ds = SequenceDataset(frames, args.seq_len, stride=args.seq_len // 2 or 1)
    sampler = StepBatchSampler(len(ds), args.batch, 0, 10**9)
    loader = torch.utils.data.DataLoader(ds, batch_sampler=sampler, num_workers=args.workers)
    it = iter(loader)
    batch = next(it)

    def next_batch() -> None:
        next(it)

    steps = {head: _step_fn(head, batch) for head in ("cfc", "lstm")}
    per_call = time_calls({**steps, "loader": next_batch}, repeats=args.repeats, min_time=0.2,
                          warmup=1)
    rows, figures = [], {}
    for name, sec in per_call.items():
        sps = args.batch / sec
        figures[name] = {"ms_per_batch": sec * 1e3, "samples_per_s": sps,
                         "frames_per_s": sps * args.seq_len}
        rows.append({"what": name if name == "loader" else f"train step ({name})",
                     "ms/batch": f"{sec * 1e3:.1f}", "samples/s": f"{sps:.1f}",
                     "frames/s": f"{sps * args.seq_len:.0f}"})
    figures["config"] = {"batch": args.batch, "seq_len": args.seq_len, "data": args.data,
                         "workers": args.workers, "threads": torch.get_num_threads(),
                         "dataset_load_s": load_s, "windows": len(ds)}
    print(f"B={args.batch} T={args.seq_len}, {torch.get_num_threads()} thread(s), "
          f"{args.workers} loader worker(s); dataset read in {load_s:.1f} s")
    print(format_table(rows, ["what", "ms/batch", "samples/s", "frames/s"]))
    ratio = figures["cfc"]["ms_per_batch"] / figures["lstm"]["ms_per_batch"]
    print(f"CfC step / LSTM step: {ratio:.2f}x; loader / CfC step throughput: "
          f"{figures['loader']['samples_per_s'] / figures['cfc']['samples_per_s']:.1f}x")
    return figures


if __name__ == "__main__":
    main()

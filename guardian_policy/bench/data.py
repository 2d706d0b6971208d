"""Benchmark: can data loading keep the trainer busy?

    guardian-policy bench data [--episodes 2] [--batch 32] [--seq-len 32] [--workers 0 2]

Measures, side by side on this machine:

- recording frames/s: the env and its pilot alone (CanyonRun + expert; the toy env if
  CanyonRun is missing), and the whole recorder writing a LeRobot dataset;
- loading: sequence windows (B, T) per second from :class:`SequenceDataset` through a
  DataLoader with the given worker counts;
- training: one behaviour-cloning step of ``GuardianPolicy(GuardianConfig())`` (canyon
  preset, recurrent mode, ``write_saliency=False``): forward, MSE on masked frames,
  backward, Adam.

and, for comparison, LeRobot's own per-item reader (``delta_timestamps``) on the same
windows. ``ms/call`` is per frame for the recording rows, per batch for the others.
Loading keeps up when its frames/s exceed the training step's.

The CanyonRun recording is the guardian's demonstration recording
(``recipes/record_canyon_expert.yaml``) built from the package alone, so that an installed
package benchmarks the same thing: :class:`~guardian_policy.recording.config.RecordConfig`'s
defaults (float32 image copy) plus :data:`CANYON_OVERRIDES` (CanyonRun regular with the
F-16 at 20 Hz, the state names, the expert's 40 m preferred clearance, the closed-loop
stick perturbations, seed 1000, robot type f16), then ``--episodes`` and ``--max-steps``.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.modules import set_recurrent_mode

from guardian_policy.bench.timing import format_table, time_calls
from guardian_policy.data import SequenceDataset, make_dataloader
from guardian_policy.data.loading import load_frames, open_dataset
from guardian_policy.pilots import make_pilot, reset_pilot
from guardian_policy.policies import GuardianConfig, GuardianPolicy
from guardian_policy.recording.record import parse_config, run
from guardian_policy.recording.recorder import make_env
from guardian_policy.recording.toy import toy_record_config


def _canyon_available() -> bool:
    try:
        import guardian_policy.envs  # noqa: F401
        from guardian_policy.envs.canyon.expert import CanyonExpert  # noqa: F401
    except ImportError:
        return False
    return True


#: ``--a.b=value`` overrides of the recording defaults that make the guardian's
#: demonstration recording (what ``recipes/record_canyon_expert.yaml`` flies and writes)
CANYON_OVERRIDES: tuple[str, ...] = (
    "--env.kwargs={mode: regular, aircraft: f16, control_rate: 20.0}",
    "--env.fps=20",
    "--env.state_names=[airspeed,height,roll,pitch,heading_error,lateral_offset,"
    "flight_path_angle,roll_rate,pitch_rate]",
    "--pilot.kwargs={preferred_clearance: 40.0}",
    "--dataset.robot_type=f16",
    "--augment.enabled=true",
    "--augment.mode=action",
    "--augment.start_probability=0.01",
    "--augment.warmup_steps=40",
    "--augment.min_steps=3",
    "--augment.max_steps=8",
    "--augment.magnitude=0.3",
    "--seed=1000",
)


def _record_config(root: str, episodes: int, max_steps: int, canyon: bool):
    if not canyon:
        return toy_record_config(root, episodes=episodes, max_steps=max_steps)
    return parse_config([
        *CANYON_OVERRIDES,
        f"--dataset.root={root}",
        f"--episodes={episodes}",
        f"--max_steps={max_steps}",
        "--progress=false",
    ])


def _env_pilot_rate(cfg, steps: int) -> float:
    """Frames/s of env.step + pilot.act alone (no dataset)."""
    env = make_env(cfg.env)
    pilot = make_pilot(cfg.pilot.name, env, profile=cfg.pilot.profile, **cfg.pilot.kwargs)
    n, seed, start = 0, cfg.seed, time.perf_counter()
    obs, info = env.reset(seed=seed)
    reset_pilot(pilot, seed)
    while n < steps:
        obs, _, term, trunc, info = env.step(np.asarray(pilot.act(obs, info), np.float32))
        n += 1
        if term or trunc:
            seed += 1
            obs, info = env.reset(seed=seed)
            reset_pilot(pilot, seed)
    rate = n / (time.perf_counter() - start)
    env.close()
    return rate


def _record_figures(root: str, episodes: int, max_steps: int, canyon: bool, env_steps: int) -> dict:
    """Env-only and full-recorder frames/s (run in a child process)."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    import lerobot.datasets.lerobot_dataset  # noqa: F401  (imports are not recording time)

    cfg = _record_config(root, episodes, max_steps, canyon)
    out = {"env_pilot_frames_per_s": _env_pilot_rate(cfg, env_steps)}
    start = time.perf_counter()
    summary = run(cfg)
    out["record_frames"] = summary.frames
    out["record_frames_per_s"] = summary.frames / (time.perf_counter() - start)
    return out


def _loader_rate(loader, batches: int) -> float:
    """Batches/s over ``batches`` batches after the first (worker start-up excluded)."""
    it = iter(loader)
    next(it)
    n, start = 0, time.perf_counter()
    for _ in range(batches):
        try:
            next(it)
        except StopIteration:
            it = iter(loader)
            next(it)
        n += 1
    return n / (time.perf_counter() - start)


def _train_step_fn(batch: int, seq_len: int, device: str = "cpu"):
    config = GuardianConfig()
    policy = GuardianPolicy(config, write_saliency=False).to(device)
    opt = torch.optim.Adam(policy.parameters(), lr=1e-3)
    obs = torch.rand(batch, seq_len, *config.image_shape, device=device)
    target = torch.rand(batch, seq_len, config.action_dim, device=device) * 2 - 1
    mask = torch.ones(batch, seq_len, dtype=torch.bool, device=device)
    is_init = torch.zeros(batch, seq_len, 1, dtype=torch.bool, device=device)
    is_init[:, 0] = True
    sync = torch.cuda.synchronize if str(device).startswith("cuda") else (lambda: None)

    def step() -> None:
        td = TensorDict({config.observation_key: obs, "is_init": is_init}, [batch, seq_len])
        with set_recurrent_mode(True):
            out = policy(td)
        loss = ((out["action"] - target) ** 2).sum(-1)[mask].mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sync()

    return step


def main(argv: list[str] | None = None) -> dict:
    """Run the benchmark, print its table, return the figures."""
    parser = argparse.ArgumentParser(
        prog="guardian-policy bench data",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--episodes", type=int, default=2, help="episodes recorded (default 2)")
    parser.add_argument("--max-steps", type=int, default=600, help="step cap per episode (600)")
    parser.add_argument("--env-steps", type=int, default=1000, help="steps of the env-only timing")
    parser.add_argument(
        "--dataset", default=None, help="dataset to load from (default: the one just recorded)"
    )
    parser.add_argument("--batch", type=int, default=32, help="sequences per batch (32)")
    parser.add_argument("--seq-len", type=int, default=32, help="frames per sequence T (32)")
    parser.add_argument(
        "--workers",
        type=int,
        nargs="+",
        default=[0, 2],
        help="DataLoader worker counts to time (0 2)",
    )
    parser.add_argument("--batches", type=int, default=30, help="batches timed per loader (30)")
    parser.add_argument("--device", default="cpu", help="device of the training step (cpu)")
    parser.add_argument(
        "--toy", action="store_true", help="use the toy env even if CanyonRun exists"
    )
    args = parser.parse_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    canyon = _canyon_available() and not args.toy
    env_name = "CanyonRun + expert" if canyon else "toy env + toy pilot"
    rows, figures = [], {"env": env_name, "threads": torch.get_num_threads()}
    with tempfile.TemporaryDirectory() as tmp:
        root = str(Path(tmp) / "bench")
        # The env (Embree's thread pool spins after ray casting) would slow this process's
        # loader timings, so recording runs in a child process of its own.
        with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
            rec = pool.submit(
                _record_figures, root, args.episodes, args.max_steps, canyon, args.env_steps
            ).result()
        figures.update(rec)
        rows.append(
            {
                "what": f"env + pilot ({env_name})",
                "ms/call": f"{1e3 / rec['env_pilot_frames_per_s']:.2f}",
                "frames/s": f"{rec['env_pilot_frames_per_s']:,.0f}",
            }
        )
        rows.append(
            {
                "what": f"record to LeRobot ({rec['record_frames']} frames)",
                "ms/call": f"{1e3 / rec['record_frames_per_s']:.2f}",
                "frames/s": f"{rec['record_frames_per_s']:,.0f}",
            }
        )
        image_name = "raycast" if canyon else "camera"

        source = args.dataset or root

        class _Shape:  # take the dataset's own image shape (toy data is smaller)
            image_shape = None
            action_dim = None

        lr = open_dataset(source)
        _Shape.image_shape = tuple(lr.meta.features[f"observation.images.{image_name}"]["shape"])
        _Shape.action_dim = lr.meta.features["action"]["shape"][0]
        start = time.perf_counter()
        frames = load_frames(lr, _Shape, image_name=image_name)
        figures["open_s"] = time.perf_counter() - start
        rows.append(
            {
                "what": f"open + read columns ({len(frames.columns['index'])} frames)",
                "ms/call": f"{1e3 * figures['open_s']:.0f}",
            }
        )
        ds = SequenceDataset(frames, args.seq_len, stride=1)
        per_frame = args.batch * args.seq_len
        for w in args.workers:
            loader = make_dataloader(ds, args.batch, num_workers=w, seed=0, drop_last=True)
            bps = _loader_rate(loader, args.batches)
            figures[f"load_workers{w}_samples_per_s"] = bps * args.batch
            figures[f"load_workers{w}_frames_per_s"] = bps * per_frame
            rows.append(
                {
                    "what": f"load B={args.batch} T={args.seq_len}, {w} workers",
                    "ms/call": f"{1e3 / bps:.1f}",
                    "samples/s": f"{bps * args.batch:,.0f}",
                    "frames/s": f"{bps * per_frame:,.0f}",
                }
            )
            del loader
        # For comparison: LeRobot's own per-item reader with the same windows.
        keys = [frames.observation_feature, "action"]
        lr_seq = open_dataset(source, delta_timestamps=ds.delta_timestamps(keys))
        n_items = max(8, args.batch // 2)
        start = time.perf_counter()
        for i in range(n_items):
            lr_seq[i % len(lr_seq)]
        sps = n_items / (time.perf_counter() - start)
        figures["lerobot_delta_timestamps_samples_per_s"] = sps
        rows.append(
            {
                "what": f"(LeRobotDataset delta_timestamps T={args.seq_len}, 0 workers)",
                "ms/call": f"{1e3 * args.batch / sps:.1f}",
                "samples/s": f"{sps:,.0f}",
                "frames/s": f"{sps * args.seq_len:,.0f}",
            }
        )
    step = _train_step_fn(args.batch, args.seq_len, args.device)
    t = time_calls({"train": step}, repeats=5, min_time=0.2, warmup=2)["train"]
    figures["train_device"] = args.device
    figures["train_step_s"] = t
    figures["train_samples_per_s"] = args.batch / t
    figures["train_frames_per_s"] = per_frame / t
    rows.append(
        {
            "what": f"train step GuardianPolicy B={args.batch} T={args.seq_len} ({args.device})",
            "ms/call": f"{1e3 * t:.1f}",
            "samples/s": f"{args.batch / t:,.0f}",
            "frames/s": f"{per_frame / t:,.0f}",
        }
    )
    best = max(figures[f"load_workers{w}_frames_per_s"] for w in args.workers)
    figures["loading_keeps_up"] = best >= figures["train_frames_per_s"]
    figures["load_to_train_ratio"] = best / figures["train_frames_per_s"]
    print(format_table(rows, ["what", "ms/call", "samples/s", "frames/s"]))
    print(
        f"loading / training throughput: {figures['load_to_train_ratio']:.1f}x "
        f"({'keeps up' if figures['loading_keeps_up'] else 'does NOT keep up'}); "
        f"{figures['threads']} torch threads"
    )
    return figures


if __name__ == "__main__":
    main()

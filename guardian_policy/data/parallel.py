"""Parallel recording: worker processes each record a block of seeds into their own
dataset; the parts are then merged into one with LeRobot 0.4.4's ``aggregate_datasets``.

Seeds are split into contiguous blocks (worker ``k`` gets the ``k``-th block), so the
merged dataset lists episodes in seed order. The merge re-indexes episodes and frames
(LeRobot does that) and concatenates our per-episode metadata with the same offsets.

Interruption: Ctrl-C reaches every process of the terminal's group; SIGTERM sent to the
parent is forwarded to the workers. Each worker drops its partial episode and finalizes;
the parent then merges the completed episodes of all workers.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import shutil
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from guardian_policy.data.config import RecordConfig
from guardian_policy.data.metadata import (
    read_episode_meta,
    read_recording_meta,
    write_episode_meta,
    write_recording_meta,
)
from guardian_policy.data.recorder import RecordSummary, StopRequest


def split_seeds(seeds: Sequence[int], workers: int) -> list[list[int]]:
    """Contiguous, nearly equal blocks of ``seeds`` (empty blocks dropped)."""
    n, k = len(seeds), max(1, min(workers, len(seeds)))
    bounds = [round(i * n / k) for i in range(k + 1)]
    return [list(seeds[bounds[i] : bounds[i + 1]]) for i in range(k) if bounds[i + 1] > bounds[i]]


def merge_datasets(
    roots: Sequence[str | Path], out_root: str | Path, repo_id: str = "local/merged"
) -> Path:
    """Merge LeRobot datasets into a new one at ``out_root``: their episodes in order.

    Uses ``lerobot.datasets.aggregate.aggregate_datasets`` (fps, robot_type and features
    must agree), one data file per part; our ``meta/guardian_episodes.jsonl`` lines are
    concatenated with ``episode_index`` shifted by the episodes before them.

    Returns:
        ``out_root``.
    """
    from lerobot.datasets.aggregate import aggregate_datasets
    from lerobot.datasets.utils import load_info, write_info

    import datasets

    datasets.disable_progress_bars()
    roots = [Path(r) for r in roots]
    if not roots:
        raise ValueError("roots must name at least one dataset. Got [].")
    for r in roots:
        if not (r / "meta" / "info.json").exists():
            raise FileNotFoundError(f"roots: {r} is not a LeRobot dataset (no meta/info.json).")
    out_root = Path(out_root)
    if out_root.exists():
        raise FileExistsError(f"out_root {str(out_root)!r} already exists.")
    # LeRobot 0.4.4 appends a part to the previous data file with pandas.concat, which
    # fails on Array3D columns (our float image copy: "'PandasArrayExtensionDtype' object
    # has no attribute 'v'"). A tiny file-size limit makes every part its own data file,
    # so nothing is concatenated; the limit is restored in info.json afterwards.
    aggregate_datasets(
        [f"{repo_id}_part{i}" for i in range(len(roots))],
        repo_id,
        roots=roots,
        aggr_root=out_root,
        data_files_size_in_mb=1e-9,
    )
    info = load_info(out_root)
    info["data_files_size_in_mb"] = load_info(roots[0])["data_files_size_in_mb"]
    write_info(info, out_root)
    records, offset = [], 0

    for r in roots:
        for rec in read_episode_meta(r):
            records.append({**rec, "episode_index": rec["episode_index"] + offset})
        offset += load_info(r)["total_episodes"]
    if records:
        write_episode_meta(out_root, records)
    first = read_recording_meta(roots[0])
    if first is not None:
        seeds = [s for r in roots for s in (read_recording_meta(r) or {}).get("seeds", [])]
        write_recording_meta(out_root, {**first, "seeds": seeds, "merged_from": len(roots)})
    return out_root


def _worker(cfg: RecordConfig, root: str, seeds: list[int], events: mp.Queue) -> None:
    from guardian_policy.data.recorder import record_to

    def progress(ev: dict) -> None:
        events.put(ev)

    # Ctrl-C in the terminal reaches us directly; the recorder's handlers take over.
    summary = record_to(cfg, root, seeds, progress)
    events.put(
        {
            "event": "done",
            "root": root,
            "episodes": summary.episodes,
            "dropped": summary.dropped_frames,
            "interrupted": summary.interrupted,
        }
    )


def record_parallel(
    cfg: RecordConfig, root: str | Path, seeds: Sequence[int], bar=None
) -> RecordSummary:
    """Record ``seeds`` over ``cfg.workers`` processes, then merge into ``root``."""
    root = Path(root)
    if root.exists():
        raise FileExistsError(f"dataset.root {str(root)!r} already exists.")
    parts_dir = root.parent / f".{root.name}.parts"
    if parts_dir.exists():
        shutil.rmtree(parts_dir)
    parts_dir.mkdir(parents=True)
    blocks = split_seeds(list(seeds), cfg.workers)
    ctx = mp.get_context("spawn")  # JSBSim, Embree and tqdm locks do not survive fork well
    events = ctx.Queue()
    procs = []
    part_roots = [str(parts_dir / f"worker{k:02d}") for k in range(len(blocks))]
    for block, part in zip(blocks, part_roots, strict=True):
        p = ctx.Process(target=_worker, args=(cfg, part, block, events), daemon=False)
        p.start()
        procs.append(p)
    frames = crashes = episodes = 0
    done = 0
    with StopRequest() as stop:
        forwarded = False
        while done < len(procs):
            if stop.requested and not forwarded:
                forwarded = True
                for p in procs:
                    if p.is_alive() and p.pid is not None:
                        os.kill(p.pid, signal.SIGTERM)
            try:
                ev = events.get(timeout=0.2)
            except queue.Empty:
                if all(not p.is_alive() for p in procs) and events.empty():
                    break  # a worker died without reporting (it printed its error)
                continue
            if ev["event"] == "episode":
                episodes += 1
                frames += ev["frames"]
                crashes += int(ev["crash"])
                if bar is not None:
                    bar.set_postfix(frames=frames, crashes=crashes, refresh=False)
                    bar.update(1)
            elif ev["event"] == "done":
                done += 1
        for p in procs:
            p.join()
    failed = [p for p in procs if p.exitcode not in (0, None)]
    present = [r for r in part_roots if (Path(r) / "meta" / "info.json").exists()]
    if present:
        merge_datasets(present, root, repo_id=cfg.dataset.repo_id)
        shutil.rmtree(parts_dir, ignore_errors=True)
    else:
        shutil.rmtree(parts_dir, ignore_errors=True)
        print(f"no episode was completed; nothing written to {root}.", file=sys.stderr)
    if failed:
        codes = [p.exitcode for p in failed]
        raise RuntimeError(
            f"{len(failed)} recording worker(s) failed (exit codes {codes}); the completed "
            f"episodes of the others were merged into {root}."
            if present
            else f"{len(failed)} recording worker(s) failed (exit codes {codes})."
        )
    return RecordSummary(str(root), episodes, frames, crashes, stop.requested, 0)

"""Parallel recording: worker processes each record a block of seeds into their own
dataset; the parts are then merged into one with LeRobot 0.4.4's ``aggregate_datasets``.

Seeds are split into contiguous blocks (worker ``k`` gets the ``k``-th block), so the
merged dataset lists episodes in seed order. The merge re-indexes episodes and frames
(LeRobot does that) and concatenates our per-episode metadata with the same offsets.

Interruption: Ctrl-C reaches every process of the terminal's group; SIGTERM sent to the
parent is forwarded to the workers. Each worker drops its partial episode and finalizes;
the parent then merges the completed episodes of all workers.

A killed parent (SIGKILL, the OOM killer): each worker asked the kernel at its start
(``prctl(PR_SET_PDEATHSIG, SIGTERM)``, :func:`~guardian_policy.utils.processes.die_with_parent`;
Linux only) for a SIGTERM when the parent dies, so it stops at its next step like on
Ctrl-C instead of flying on unseen. The parts stay in the hidden ``.ROOT.parts/`` folder
with the plan of the recording (``plan.json``: config and seed blocks), every completed
episode committed (:mod:`~guardian_policy.data.durable`). The same command run again
resumes them: each part is repaired and completed, then all are merged. A rerun with
another config refuses and names the folder; ``--dataset.overwrite=true`` discards it.
Parts are never deleted without a message.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import queue
import shutil
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from guardian_policy.data.durable import atomic_write_text, read_commit, write_commit
from guardian_policy.data.metadata import (
    read_episode_meta,
    read_recording_meta,
    write_episode_meta,
    write_recording_meta,
)
from guardian_policy.recording.config import RecordConfig
from guardian_policy.recording.recorder import (
    RecordSummary,
    StopRequest,
    check_recordable,
    config_dict,
    config_differences,
    record_to,
    remove_for_overwrite,
    resume_plan,
)
from guardian_policy.utils.files import read_json
from guardian_policy.utils.processes import die_with_parent

PLAN = "plan.json"
"""File of the parts folder: the config and the seed block of each worker."""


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
    # LeRobot loads only when a dataset is opened or written
    from lerobot.datasets.aggregate import aggregate_datasets

    # LeRobot loads only when a dataset is opened or written
    from lerobot.datasets.utils import load_info, write_info

    # Hugging Face datasets loads only with a dataset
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
    info, first_info = load_info(out_root), load_info(roots[0])
    for key in ("data_files_size_in_mb", "video_files_size_in_mb"):
        info[key] = first_info[key]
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
    write_commit(out_root)  # a later recording can resume the merged dataset
    return out_root


def _worker(
    cfg: RecordConfig, root: str, seeds: list[int], events: mp.Queue, parent_pid: int
) -> None:
    die_with_parent(parent_pid)

    def progress(ev: dict) -> None:
        events.put(ev)

    try:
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
    finally:
        # At exit the queue's feeder thread delivers what is still buffered (the last
        # episode and "done"; skipping that lost them from the parent's tally). With the
        # parent gone nobody reads, and exiting must not wait on it.
        if os.getppid() != parent_pid:
            events.cancel_join_thread()


def parts_folder(root: str | Path) -> Path:
    """The hidden folder beside ``root`` where the workers record their parts."""
    root = Path(root)
    return root.parent / f".{root.name}.parts"


def _plan(cfg: RecordConfig, root: Path, parts_dir: Path, seeds: list[int]) -> list[list[int]]:
    """The workers' seed blocks: the stored plan of an interrupted recording of the same
    config and seeds (resumed), else a new plan written to ``parts_dir``."""
    path = parts_dir / PLAN
    if parts_dir.exists() and not path.is_file():
        # the plan is written before any worker starts: no plan, no recorded episode
        print(f"removing {parts_dir}: it holds no recording plan (a run killed before its "
              "workers started).", file=sys.stderr, flush=True)
        shutil.rmtree(parts_dir)
    if parts_dir.exists():
        plan = read_json(path)
        blocks = [[int(s) for s in b] for b in plan["blocks"]]
        differ = config_differences(plan["config"], cfg)
        planned = [s for b in blocks for s in b]
        if differ or planned != seeds:
            what = differ or (f"seeds {planned[0]}..{planned[-1]}, {len(planned)} episodes there; "
                              f"{seeds[0]}..{seeds[-1]}, {len(seeds)} here")
            raise FileExistsError(
                f"{parts_dir} holds the parts of an interrupted parallel recording into "
                f"{root} of another config ({what}). Rerun "
                "with its config to resume and merge them, or pass --dataset.overwrite=true "
                "to discard them."
            )
        print(f"resuming the interrupted parallel recording in {parts_dir} ({len(blocks)} "
              "parts).", file=sys.stderr, flush=True)
        return blocks
    blocks = split_seeds(seeds, cfg.workers)
    parts_dir.mkdir(parents=True)
    atomic_write_text(path, json.dumps({"config": config_dict(cfg), "blocks": blocks}, indent=2))
    return blocks


def record_parallel(
    cfg: RecordConfig,
    root: str | Path,
    seeds: Sequence[int],
    bar=None,
    *,
    overwrite: bool = False,
) -> RecordSummary:
    """Record ``seeds`` over ``cfg.workers`` processes, then merge into ``root``.

    ``root`` must not exist (``overwrite`` removes it and any parts folder, once the env
    and the pilot have been built). A parts folder left by a killed run of the same config
    is resumed (see the module docstring).
    """
    root = Path(root)
    seeds = [int(s) for s in seeds]
    parts_dir = parts_folder(root)
    check_recordable(cfg)  # a bad config must fail before anything is removed
    if overwrite:
        remove_for_overwrite(root)
        remove_for_overwrite(parts_dir)
    if root.exists():
        if parts_dir.exists():
            raise FileExistsError(
                f"dataset.root {str(root)!r} already exists beside {parts_dir}, the parts of "
                f"its parallel recording (a run killed right after its merge). Check {root}, "
                f"then remove {parts_dir}; or pass --dataset.overwrite=true."
            )
        todo, done = resume_plan(cfg, root, seeds)
        raise FileExistsError(
            f"dataset.root {str(root)!r} already exists"
            + (f" and holds an unfinished recording ({len(done)} of {len(seeds)} episodes); "
               "resume it with --workers=1" if todo else "")
            + ". Choose another root or pass --dataset.overwrite=true."
        )
    blocks = _plan(cfg, root, parts_dir, seeds)
    ctx = mp.get_context("spawn")  # JSBSim, Embree and tqdm locks do not survive fork well
    events = ctx.Queue()
    procs = []
    part_roots = [str(parts_dir / f"worker{k:02d}") for k in range(len(blocks))]
    before = 0
    for block, part in zip(blocks, part_roots, strict=True):
        if Path(part).exists() and read_commit(part) is None:
            print(f"removing {part}: its worker was killed before it completed an episode.",
                  file=sys.stderr, flush=True)
            shutil.rmtree(part)
        if Path(part).exists():
            todo, done = resume_plan(cfg, part, block)
            before += len(done)
            if not todo:
                continue  # this part was complete before the kill
        p = ctx.Process(target=_worker, args=(cfg, part, block, events, os.getpid()), daemon=False)
        p.start()
        procs.append(p)
    if bar is not None and before:
        bar.update(before)
    frames = crashes = episodes = 0
    done_count = 0
    with StopRequest() as stop:
        forwarded = False
        while done_count < len(procs):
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
                done_count += 1
        for p in procs:
            p.join()
    failed = [p for p in procs if p.exitcode not in (0, None)]
    present = [r for r in part_roots if (Path(r) / "meta" / "info.json").exists()]
    if present:
        # merged beside the parts, then moved into place: a kill during the merge leaves
        # the parts, and the rerun merges again
        merged = parts_dir / "merged"
        if merged.exists():
            print(f"removing {merged}, a merge that did not finish.", file=sys.stderr, flush=True)
            shutil.rmtree(merged)
        merge_datasets(present, merged, repo_id=cfg.dataset.repo_id)
        os.replace(merged, root)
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
    summary = RecordSummary(str(root), episodes, frames, crashes, stop.requested, 0)
    summary.resumed_from = before
    return summary

"""Crash-safe recording: every completed episode is on disk, whole, when it completes.

LeRobot 0.4.4 keeps its parquet writers open across episodes and buffers the episode
metadata (ten episodes by default); only ``finalize()`` writes the parquet footers. A
recorder killed by SIGKILL, the OOM killer or a power cut therefore leaves data files
without footers, no ``meta/episodes/`` and an ``info.json`` that counts episodes nobody
can read. Here each episode is *committed* instead:

1. the dataset's file size limits are set to (almost) zero once, so LeRobot itself starts
   a new data, episode-metadata and video file for every episode (a closed file is never
   reopened and overwritten, and no video is re-muxed into an older one);
2. after ``save_episode``, :func:`commit_episode` calls ``finalize()`` (footers written,
   metadata buffer flushed), syncs the episode's files to disk and then writes
   ``meta/guardian_commit.json`` atomically: the committed episode count, frame count,
   ``info.json`` and ``stats.json``. That file is the commit point.

A kill between two commits leaves at most one unfinished episode's files beside the
committed ones; :func:`repair_recording` (run by the next ``record`` on the same root)
deletes them and restores ``info.json``, ``stats.json`` and ``meta/guardian_episodes.jsonl``
to the last commit. A kill while the env is being flown (nearly all of a recording's
time) leaves a dataset that ``LeRobotDataset`` opens as it is. After a power cut, where
``info.json`` may not have reached the disk, repair before loading (``record`` again, or
:func:`repair_recording`).

Cost: one ``finalize`` and a few ``fsync`` per episode (milliseconds against an episode's
seconds of flight), and one parquet file per episode instead of one per 100 MB.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from guardian_policy.data.metadata import EPISODES_META
from guardian_policy.utils.files import atomic_write_text, fsync_path, read_json

COMMIT_META = "meta/guardian_commit.json"
"""The commit point: ``episodes``, ``frames``, ``info`` and ``stats`` at the last commit."""

ONE_FILE_PER_EPISODE_MB = 1e-9
"""File size limit (MB) that makes LeRobot start a new file for every episode."""


def one_file_per_episode(dataset: Any) -> None:
    """Set a new ``LeRobotDataset``'s data and video file size limits so that LeRobot
    writes each episode into files of its own (``meta/info.json`` rewritten)."""
    # LeRobot loads only when a dataset is opened or written
    from lerobot.datasets.utils import write_info

    info = dataset.meta.info
    info["data_files_size_in_mb"] = ONE_FILE_PER_EPISODE_MB
    info["video_files_size_in_mb"] = ONE_FILE_PER_EPISODE_MB
    write_info(info, dataset.root)


def _episode_files(root: Path, info: dict, row: dict[str, Any]) -> list[Path]:
    """The data and video files of one episode-metadata row (scalars or 1-lists)."""

    def scalar(key: str) -> int:
        v = row[key]
        return int(v[0] if isinstance(v, list) else v)

    files = [root / info["data_path"].format(chunk_index=scalar("data/chunk_index"),
                                              file_index=scalar("data/file_index"))]
    for key, ft in info["features"].items():
        if ft["dtype"] == "video" and f"videos/{key}/chunk_index" in row:
            files.append(root / info["video_path"].format(
                video_key=key, chunk_index=scalar(f"videos/{key}/chunk_index"),
                file_index=scalar(f"videos/{key}/file_index")))
    return files


def commit_episode(dataset: Any) -> None:
    """Make the episode ``dataset.save_episode()`` just wrote durable: finalize (parquet
    footers, the metadata buffer), sync its files, then write the commit point.

    The dataset keeps recording afterwards: with :func:`one_file_per_episode` LeRobot
    opens new files for the next episode.
    """
    # LeRobot loads only when a dataset is opened or written
    from lerobot.datasets.utils import DEFAULT_EPISODES_PATH, STATS_PATH

    dataset.finalize()
    root, meta = Path(dataset.root), dataset.meta
    latest = meta.latest_episode
    ep_file = root / DEFAULT_EPISODES_PATH.format(
        chunk_index=latest["meta/episodes/chunk_index"][0],
        file_index=latest["meta/episodes/file_index"][0],
    )
    # info.json and stats.json need no sync: the commit holds them, and a repair restores
    # them from it
    files = [ep_file, *_episode_files(root, meta.info, latest)]
    for path in files:
        fsync_path(path)
    for folder in {p.parent for p in files}:  # the new files' directory entries
        fsync_path(folder)
    _write_commit(root, meta.info, root / STATS_PATH)


def write_commit(root: str | Path) -> None:
    """Commit a whole dataset that was written at once (a merge): its ``info.json`` and
    ``stats.json`` as they are on disk."""
    # LeRobot loads only when a dataset is opened or written
    from lerobot.datasets.utils import INFO_PATH, STATS_PATH

    root = Path(root)
    _write_commit(root, json.loads((root / INFO_PATH).read_text()), root / STATS_PATH)


def _write_commit(root: Path, info: dict[str, Any], stats_path: Path) -> None:
    record = {
        "episodes": int(info["total_episodes"]),
        "frames": int(info["total_frames"]),
        "info": info,
        "stats": json.loads(stats_path.read_text()) if stats_path.is_file() else None,
    }
    atomic_write_text(root / COMMIT_META, json.dumps(record, indent=2, default=list) + "\n")


def read_commit(root: str | Path) -> dict[str, Any] | None:
    """The commit point of a recording at ``root``; None if no episode was committed."""
    path = Path(root) / COMMIT_META
    return read_json(path) if path.is_file() else None


@dataclass
class Repair:
    """What :func:`repair_recording` kept and removed."""

    root: str
    episodes: int
    """Episodes kept (those committed)."""
    frames: int
    removed: list[str] = field(default_factory=list)
    """Files and folders removed (relative to ``root``): the unfinished episode's."""
    dropped_meta_lines: int = 0
    """Lines of ``meta/guardian_episodes.jsonl`` past the last commit, dropped."""

    @property
    def changed(self) -> bool:
        return bool(self.removed or self.dropped_meta_lines)

    def message(self) -> str:
        kept = f"kept {self.episodes} completed episodes ({self.frames} frames)"
        if not self.changed:
            return f"{self.root}: {kept}; nothing to repair."
        what = ", ".join(self.removed[:6]) + (" ..." if len(self.removed) > 6 else "")
        extra = (f"; dropped {self.dropped_meta_lines} line(s) of {EPISODES_META}"
                 if self.dropped_meta_lines else "")
        return f"repaired {self.root}: {kept}; removed the unfinished episode's files ({what}){extra}."


def _scratch(root: Path) -> list[Path]:
    # temporary PNGs of the episode in flight, LeRobot's temporary video folders (mkdtemp)
    return [p for p in root.iterdir()
            if p.is_dir() and (p.name == "images" or p.name.startswith("tmp"))]


def repair_recording(root: str | Path) -> Repair:
    """Bring a killed recording at ``root`` back to its last commit.

    Removes the files of an episode that was being saved when the recorder died (parquet
    files without footers, metadata of an uncommitted episode, temporary images and
    videos), restores ``meta/info.json`` and ``meta/stats.json`` from the commit point and
    cuts ``meta/guardian_episodes.jsonl`` to the committed episodes. A recording with no
    commit is reported with 0 episodes and left as it is (the caller removes it).

    Raises:
        ValueError: a committed file is damaged (naming it): that is not the trace of a
            kill, and nothing is removed.
    """
    # parquet is read only here
    import pyarrow.parquet as pq

    # LeRobot loads only when a dataset is opened or written
    from lerobot.datasets.utils import EPISODES_DIR, INFO_PATH, STATS_PATH

    root = Path(root)
    commit = read_commit(root)
    if commit is None:
        return Repair(str(root), 0, 0)
    n, info = int(commit["episodes"]), commit["info"]
    keep: set[Path] = set()
    rows_seen = 0
    doomed: list[Path] = []
    for path in sorted((root / EPISODES_DIR).glob("*/*.parquet")):
        if rows_seen >= n:
            doomed.append(path)  # written after the commit, readable or not
            continue
        try:
            table = pq.read_table(path)
        except Exception as err:  # noqa: BLE001 - pyarrow raises several kinds
            raise ValueError(f"{path} is a committed episode-metadata file but cannot be read "
                             f"({err}); the dataset is damaged, not interrupted.") from err
        rows = table.to_pylist()
        if any(r["episode_index"] >= n for r in rows):
            raise ValueError(f"{path} mixes committed episodes with later ones; it was not "
                             "written by the crash-safe recorder and cannot be repaired.")
        rows_seen += len(rows)
        keep.add(path)
        for r in rows:
            keep.update(_episode_files(root, info, r))
    if rows_seen != n:
        raise ValueError(f"{root / EPISODES_DIR} lists {rows_seen} episodes, {root / COMMIT_META} "
                         f"committed {n}; the dataset is damaged, not interrupted.")
    for folder in ("data", "videos"):
        if (root / folder).is_dir():
            doomed += [p for p in sorted((root / folder).rglob("*")) if p.is_file() and p not in keep]
    missing = [p for p in keep if not p.is_file()]
    if missing:
        raise ValueError(f"{missing[0]} belongs to a committed episode but is missing; the "
                         "dataset is damaged, not interrupted.")
    lines = (root / EPISODES_META).read_text().splitlines() if (root / EPISODES_META).is_file() else []
    records = []
    for k, line in enumerate(lines[:n], 1):
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as err:
            raise ValueError(f"{root / EPISODES_META} line {k} (a committed episode) must be "
                             f"valid JSON. Got {err.msg}.") from err
    if len(records) != n:
        raise ValueError(f"{root / EPISODES_META} has {len(records)} lines for {n} committed "
                         "episodes; the dataset is damaged, not interrupted.")

    removed = [str(p.relative_to(root)) for p in doomed]
    for p in doomed:
        p.unlink()
    for p in _scratch(root):
        removed.append(str(p.relative_to(root)) + "/")
        shutil.rmtree(p)
    atomic_write_text(root / INFO_PATH, json.dumps(info, indent=4) + "\n")
    if commit.get("stats") is not None:
        atomic_write_text(root / STATS_PATH, json.dumps(commit["stats"], indent=4) + "\n")
    dropped = len([ln for ln in lines[n:] if ln.strip()])
    if dropped:
        atomic_write_text(root / EPISODES_META, "".join(ln + "\n" for ln in lines[:n]))
    return Repair(str(root), n, int(commit["frames"]), removed, dropped)

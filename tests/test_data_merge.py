"""Merging worker datasets (LeRobot's aggregate_datasets) gives their union, in order, with
our per-episode metadata re-indexed; --workers records in parallel and merges."""

from __future__ import annotations

import numpy as np
import pytest

from guardian_policy.data import open_dataset
from guardian_policy.data.metadata import read_episode_meta, read_recording_meta
from guardian_policy.recording import merge_datasets
from guardian_policy.recording.parallel import split_seeds
from guardian_policy.recording.recorder import record_to
from guardian_policy.recording.toy import toy_record_config

COLS = [
    "complementary_info.camera_float",
    "observation.images.camera",
    "observation.state",
    "action",
    "complementary_info.applied_action",
    "crash",
    "frame_index",
    "timestamp",
]


def _cols(root):
    return open_dataset(root).hf_dataset.with_format(
        "numpy", columns=COLS + ["episode_index", "index"]
    )[:]


def test_split_seeds_contiguous():
    assert split_seeds(list(range(7)), 3) == [[0, 1], [2, 3, 4], [5, 6]]
    assert split_seeds([4, 5], 5) == [[4], [5]]


def test_merge_equals_union(tmp_path):
    parts = []
    for k, seeds in enumerate([[0, 1], [2, 3, 4]]):
        root = tmp_path / f"w{k}"
        record_to(toy_record_config(str(root), max_steps=12 + k), root, seeds)
        parts.append(root)
    out = merge_datasets(parts, tmp_path / "merged", repo_id="local/merged")
    merged = _cols(out)
    a, b = _cols(parts[0]), _cols(parts[1])
    for key in COLS:
        np.testing.assert_array_equal(merged[key], np.concatenate([a[key], b[key]]))
    np.testing.assert_array_equal(
        merged["episode_index"], np.concatenate([a["episode_index"], b["episode_index"] + 2])
    )
    np.testing.assert_array_equal(merged["index"], np.arange(len(merged["index"])))
    meta = read_episode_meta(out)
    assert [m["episode_index"] for m in meta] == [0, 1, 2, 3, 4]
    assert [m["seed"] for m in meta] == [0, 1, 2, 3, 4]
    assert read_recording_meta(out)["seeds"] == [0, 1, 2, 3, 4]
    ds = open_dataset(out)
    assert ds.meta.total_episodes == 5 and ds.meta.stats["action"]["count"][0] == len(
        merged["index"]
    )
    with pytest.raises(FileExistsError, match="already exists"):
        merge_datasets(parts, out)


@pytest.mark.slow
def test_workers_record_and_merge(tmp_path):
    from guardian_policy.recording.record import run

    root = tmp_path / "par"
    cfg = toy_record_config(str(root), episodes=4, max_steps=10, seed=20)
    cfg.workers = 2
    summary = run(cfg)
    assert summary.episodes == 4 and summary.frames == 40
    meta = read_episode_meta(root)
    assert [m["seed"] for m in meta] == [20, 21, 22, 23]
    assert open_dataset(root).meta.total_episodes == 4
    assert not (tmp_path / ".par.parts").exists()
    frames = _cols(root)
    assert (np.diff(frames["index"]) == 1).all() and frames["frame_index"].max() == 9

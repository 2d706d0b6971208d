"""Sequence loading: windows never cross episodes unmasked, agree with LeRobot's
delta_timestamps, splits and loaders are reproducible, bad files and features fail
with messages that name them."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from guardian_policy.data import (
    DatasetFileError,
    FeatureMismatchError,
    SequenceDataset,
    batch_to_tensordict,
    check_features,
    load_normalization_stats,
    make_dataloader,
    open_dataset,
    split_episodes,
)
from guardian_policy.data.loading import load_frames
from guardian_policy.recording.recorder import record_to
from guardian_policy.recording.toy import toy_record_config


class ToyConfig:
    image_shape = (3, 12, 16)
    action_dim = 2


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    # episodes of different lengths (crashes cut some short): 25 steps, some fewer
    root = tmp_path_factory.mktemp("load") / "toy"
    cfg = toy_record_config(str(root), episodes=5, max_steps=25, seed=3)
    cfg.pilot.kwargs = {"gain": -3.0, "noise": 0.3}  # steers away from the center: crashes
    record_to(cfg, root, list(range(3, 8)))
    return root


@pytest.fixture(scope="module")
def frames(root):
    return load_frames(root, ToyConfig, image_name="camera")


def test_the_image_name_defaults_to_the_datasets_one_image(root, frames):
    """Without an image_name the loader reads the dataset's one image, the env observation it
    was recorded from (the toy env's "camera", the shipped canyon dataset's "raycast")."""
    from guardian_policy.data.features import dataset_image_name

    found = load_frames(root, ToyConfig)
    assert found.image_name == frames.image_name == "camera"
    assert found.observation_feature == frames.observation_feature
    for key, column in frames.columns.items():
        assert np.array_equal(found.columns[key], column), key
    assert SequenceDataset(SMALL, 16).frames.image_name == "raycast"
    for features, got in (({"action": {}}, "none"), ({"observation.images.a": {}, "observation.images.b": {}},
                                                    "['a', 'b']")):
        with pytest.raises(ValueError, match=rf"image_name must name the image.*my/data.*Got {re.escape(got)}"):
            dataset_image_name(features, "my/data")


@pytest.mark.parametrize("seq_len,stride", [(8, None), (8, 3), (40, None), (1, None)])
def test_windows_never_cross_episodes_unmasked(frames, seq_len, stride):
    ds = SequenceDataset(frames, seq_len, stride=stride)
    lengths = {e: b - a for e, (a, b) in frames.episodes.items()}
    covered = {e: set() for e in lengths}
    for i in range(len(ds)):
        s = ds[i]
        m = s["mask"]
        assert m[0] and s["is_init"][0, 0] and not s["is_init"][1:].any()
        n = int(m.sum())
        assert m[:n].all() and not m[n:].any(), "padding only at the end"
        ep = s["episode_index"][0].item()
        assert (s["episode_index"][:n] == ep).all()
        f = s["frame_index"][:n]
        assert (f == f[0] + torch.arange(n)).all()
        assert f[-1] < lengths[ep] and (n == seq_len or f[-1] == lengths[ep] - 1)
        covered[ep].update(f.tolist())
        assert s["observation"].shape == (seq_len, 3, 12, 16)
    assert all(covered[e] == set(range(lengths[e])) for e in lengths)
    assert len(set(lengths.values())) > 1, "the fixture should have unequal episodes"


def test_windows_equal_lerobot_delta_timestamps(root, frames):
    T = 10
    seq = SequenceDataset(frames, T)
    lr = open_dataset(root, delta_timestamps=seq.delta_timestamps(["action", "complementary_info.camera_float"]))
    for i in range(len(seq)):
        s = seq[i]
        item = lr[int(seq.windows[i, 0])]
        np.testing.assert_array_equal(~item["action_is_pad"].numpy(), s["mask"].numpy())
        np.testing.assert_array_equal(item["action"].numpy(), s["action"].numpy())
        np.testing.assert_array_equal(item["complementary_info.camera_float"].numpy(), s["observation"].numpy())


def test_eight_bit_fallback_is_within_quantization(frames, root):
    q = load_frames(root, ToyConfig, image_name="camera", prefer_float=False)
    assert q.observation_feature == "observation.images.camera"
    a, b = SequenceDataset(frames, 6)[2]["observation"], SequenceDataset(q, 6)[2]["observation"]
    assert (a - b).abs().max() <= 0.5 / 255 + 1e-6


def test_split_and_loader_are_reproducible(frames):
    train, val = split_episodes(sorted(frames.episodes), 0.4, seed=1)
    assert sorted(train + val) == sorted(frames.episodes) and not set(train) & set(val)
    assert (train, val) == split_episodes(sorted(frames.episodes), 0.4, seed=1)
    assert split_episodes(10, 0.01, seed=0)[1] != []
    ds = SequenceDataset(frames, 8, episodes=train)
    assert set(np.unique(torch.stack([ds[i]["episode_index"] for i in range(len(ds))]))) <= set(
        train
    )

    def first(seed, workers):
        return next(iter(make_dataloader(ds, 4, seed=seed, num_workers=workers)))

    a, b, c = first(0, 0), first(0, 2), first(1, 0)
    assert torch.equal(a["observation"], b["observation"])
    assert not torch.equal(a["frame_index"], c["frame_index"])
    td = batch_to_tensordict(a)
    assert td.batch_size == torch.Size([4, 8]) and td["is_init"].shape == (4, 8, 1)


def test_normalization_stats(root):
    stats = load_normalization_stats(root)
    assert stats["action"]["mean"].shape == (2,) and stats["observation.state"]["std"].shape == (4,)
    with pytest.raises(ValueError, match="keys must be features with statistics"):
        load_normalization_stats(root, ["observation.lidar"])


def test_feature_mismatch_lists_every_problem(root):
    class Wrong:
        image_shape = (3, 19, 33)
        action_dim = 3

    with pytest.raises(FeatureMismatchError) as err:
        load_frames(root, Wrong, image_name="camera")
    msg = str(err.value)
    assert (
        "mismatched" in msg
        and "complementary_info.camera_float: expected float32 or image (3, 19, 33)" in msg
    )
    assert "action: expected float32 (3,), got float32 (2,)" in msg
    with pytest.raises(
        FeatureMismatchError,
        match=r"missing: complementary_info.raycast_float or observation.raycast or "
        r"observation.images.raycast",
    ):
        load_frames(root, ToyConfig, image_name="raycast")  # an image the dataset lacks
    with pytest.raises(FeatureMismatchError, match="missing: action"):
        check_features({"x": {"dtype": "float32", "shape": [1]}}, {"action": (("float32",), (2,))})


def _copy(root, tmp_path):
    dst = tmp_path / "copy"
    shutil.copytree(root, dst)
    return dst, dst / "data" / "chunk-000" / "file-000.parquet"


def test_truncated_data_file_is_named(root, tmp_path):
    dst, data = _copy(root, tmp_path)
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    with pytest.raises(
        DatasetFileError, match=r"data/chunk-000/file-000.parquet: a data file is truncated"
    ):
        open_dataset(dst)


def test_missing_data_file_is_named(root, tmp_path):
    dst, data = _copy(root, tmp_path)
    data.unlink()
    with pytest.raises(DatasetFileError, match=r"file-000.parquet: a data file is missing"):
        load_frames(dst, ToyConfig, image_name="camera")


def test_missing_meta_files_are_named(root, tmp_path):
    dst, _ = _copy(root, tmp_path)
    (dst / "meta" / "stats.json").unlink()
    with pytest.raises(DatasetFileError, match="stats.json"):
        load_normalization_stats(dst)
    ep = sorted((dst / "meta" / "episodes").glob("*/*.parquet"))[0]
    ep.write_bytes(b"PAR1 not really")
    with pytest.raises(DatasetFileError, match="episodes/chunk-000/file-000.parquet"):
        open_dataset(dst)
    with pytest.raises(DatasetFileError, match="meta/info.json is missing"):
        open_dataset(tmp_path / "nowhere")


@pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::RuntimeWarning")
def test_unfinalized_dataset_is_reported(tmp_path):
    """Without finalize() LeRobot's parquet files have no footer: named, not a pyarrow trace."""
    import gymnasium as gym
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from guardian_policy.data.features import make_features, quantize_image
    from guardian_policy.recording.toy import TOY_ID

    env = gym.make(TOY_ID)
    feats = make_features(env.observation_space, env.action_space, image_key="camera")
    ds = LeRobotDataset.create(
        "local/u", fps=20, features=feats, root=tmp_path / "u", use_videos=False
    )
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        ds.add_frame(
            {
                "observation.images.camera": quantize_image(obs["camera"]),
                "complementary_info.camera_float": obs["camera"],
                "observation.state": obs["state"],
                "observation.gaze": np.zeros(3, np.float32),
                "action": np.zeros(2, np.float32),
                "complementary_info.applied_action": np.zeros(2, np.float32),
                "next.reward": np.zeros(1, np.float32),
                "next.done": np.zeros(1, bool),
                "crash": np.zeros(1, bool),
                "waypoint_caught": np.zeros(1, bool),
                "intervention": np.zeros(1, bool),
                "perturbed": np.zeros(1, bool),
                "task": "toy",
            }
        )
    ds.save_episode()
    with pytest.raises(
        DatasetFileError, match="meta/episodes: holds no episode metadata.*not finalized"
    ):
        open_dataset(tmp_path / "u")
    ds.finalize()
    assert open_dataset(tmp_path / "u").num_frames == 3


SMALL = Path(__file__).resolve().parents[1] / "datasets" / "canyon_expert_small"


@pytest.mark.skipif(not (SMALL / "meta" / "info.json").exists(), reason="no small dataset yet")
def test_small_dataset_in_repo_feeds_the_policy():
    """The shipped dataset matches GuardianConfig() and a batch runs through the policy."""
    from torchrl.modules import set_recurrent_mode

    from guardian_policy.policies import GuardianConfig, GuardianPolicy

    config = GuardianConfig()
    ds = SequenceDataset(SMALL, 16, config=config)
    assert ds.frames.observation_feature == "complementary_info.raycast_float"
    td = batch_to_tensordict(next(iter(make_dataloader(ds, 2, seed=0))))
    with set_recurrent_mode(True):
        out = GuardianPolicy(config, write_saliency=False)(td)
    assert out["action"].shape == (2, 16, 2)
    stats = load_normalization_stats(SMALL)
    assert stats["observation.state"]["mean"].shape == (9,)

"""The ForestTarget data line: a tiny recording from recipes/record_forest_expert.yaml with
the image as video, decoded back with PyAV into float windows that match the rendered
frames (PSNR), the reset schedule and the per-axis recovery bursts."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

import guardian_policy.envs  # noqa: F401  (registers ForestTarget-v0)
from guardian_policy.data import SequenceDataset, make_dataloader
from guardian_policy.data.loading import open_dataset, read_columns, read_image_column
from guardian_policy.data.metadata import read_episode_meta
from guardian_policy.data.video import psnr
from guardian_policy.recording.record import parse_config
from guardian_policy.recording.recorder import make_env, record_to

REPO = Path(__file__).resolve().parents[1]
RECIPE = REPO / "recipes" / "record_forest_expert.yaml"
IMAGE = "observation.images.image"
PSNR_MIN_DB = 30.0  # worst frame; measured 30.9 dB (mean 34.4) on these 36 frames at 72x128
STEPS = 12


SHAPE = SimpleNamespace(image_shape=(3, 72, 128), action_dim=4)  # what a policy reads


def record_tiny_forest(root: Path, episodes: int = 3, steps: int = STEPS):
    """A tiny ForestTarget expert dataset at ``root`` from the real recipe; ``(cfg, summary)``.

    ``episodes`` short flights (schedule entries 0.., seeds 3000..) of ``steps`` frames each;
    bursts made frequent so that a 12-step flight holds some. Also used by
    tests/test_training_forest.py.
    """
    cfg = parse_config([str(RECIPE), f"--episodes={episodes}", f"--max_steps={steps}",
                        f"--dataset.root={root}", "--progress=false",
                        "--augment.warmup_steps=2", "--augment.start_probability=0.4"])
    return cfg, record_to(cfg, root, [cfg.seed + i for i in range(cfg.episodes)])


@pytest.fixture(scope="module")
def forest(tmp_path_factory):
    root = tmp_path_factory.mktemp("forest") / "ds"
    # three short episodes: schedule entries 0-2 (start 0/1/2, spring/autumn/winter)
    cfg, summary = record_tiny_forest(root)
    return cfg, root, summary


def test_recipe_records_video_with_named_state_and_actions(forest):
    cfg, root, summary = forest
    assert summary.episodes == 3 and summary.frames == 3 * STEPS
    feats = open_dataset(root).meta.features
    assert feats[IMAGE]["dtype"] == "video" and tuple(feats[IMAGE]["shape"]) == (3, 72, 128)
    assert feats[IMAGE]["info"]["video.codec"] == "av1"
    assert "observation.image" not in feats  # no float copy: the video is the image
    assert feats["observation.state"]["names"] == cfg.env.state_names
    from guardian_policy.envs.forest.forest_target import STATE_KEYS

    assert tuple(cfg.env.state_names) == STATE_KEYS
    assert feats["action"]["names"] == ["vx", "vy", "vz", "yaw_rate"]
    assert list((root / "videos" / IMAGE).rglob("*.mp4"))
    assert not (root / "images").exists()  # temporary PNGs are gone
    meta = read_episode_meta(root)
    assert [m["options"] for m in meta] == cfg.env.reset_options[:3]
    assert [m["seed"] for m in meta] == [3000, 3001, 3002]


def test_recipe_schedule_covers_every_start_and_season():
    cfg = parse_config([str(RECIPE)])
    pairs = {(o["start"], o["season"]) for o in cfg.env.reset_options}
    assert len(cfg.env.reset_options) == 12 and len(pairs) == 12
    assert cfg.episodes % 12 == 0 and cfg.dataset.video and not cfg.dataset.float_copy


# LeRobot's pyav decoding goes through torchvision's (deprecated) VideoReader
@pytest.mark.filterwarnings("ignore:The video decoding and encoding capabilities")
def test_windows_are_float_images_and_match_the_rendered_frames(forest):
    """Re-fly every episode from its seed, reset options and applied commands; the decoded
    video frames must be within PSNR_MIN_DB of the rendered float images."""
    cfg, root, _ = forest
    ds = SequenceDataset(root, 8, config=SHAPE, image_name="image")
    batch = next(iter(make_dataloader(ds, batch_size=3, shuffle=False)))
    obs = batch["observation"]
    assert tuple(obs.shape) == (3, 8, 3, 72, 128) and obs.dtype.is_floating_point
    assert 0.0 <= float(obs.min()) and float(obs.max()) <= 1.0
    assert tuple(batch["action"].shape) == (3, 8, 4)
    # every frame once (stride = T), the last window of each episode padded
    assert int(ds[1]["mask"].sum()) == STEPS - 8

    lr = open_dataset(root)
    decoded = read_image_column(lr, IMAGE)  # (N, 3, 72, 128) uint8
    cols = read_columns(lr, ["complementary_info.applied_action", "episode_index"])
    env = make_env(cfg.env)
    rendered = []
    try:
        for m in read_episode_meta(root):
            o, _ = env.reset(seed=m["seed"], options=m["options"])
            for a in cols["complementary_info.applied_action"][cols["episode_index"] == m["episode_index"]]:
                rendered.append(o["image"])
                o, *_ = env.step(a)
    finally:
        env.close()
    db = psnr(decoded, np.stack(rendered))
    assert db.min() > PSNR_MIN_DB, db
    # the window loader returns the same decoded frames, scaled to [0, 1]
    np.testing.assert_allclose(ds[0]["observation"].numpy(), decoded[:8] / 255.0, atol=1e-6)
    # and LeRobot's own decoding (pyav backend, set explicitly) agrees with ours
    item = lr[STEPS + 3][IMAGE].numpy()
    np.testing.assert_allclose(item, decoded[STEPS + 3] / 255.0, atol=1e-6)


def test_bursts_use_the_per_axis_magnitudes_and_keep_the_expert_label(forest):
    cfg, root, _ = forest
    c = read_columns(open_dataset(root), ["action", "complementary_info.applied_action", "perturbed"])
    pert = c["perturbed"].reshape(-1)
    assert pert.any() and not pert.all()
    np.testing.assert_array_equal(c["action"][~pert], c["complementary_info.applied_action"][~pert])
    assert (np.abs(c["complementary_info.applied_action"][pert]) <= np.array(cfg.augment.axis_magnitude) + 1e-6).all()
    assert (c["action"][pert] != c["complementary_info.applied_action"][pert]).any(axis=1).all()


def test_axis_magnitude_must_match_the_action_size():
    from guardian_policy.recording.augment import AugmentConfig, Perturber

    with pytest.raises(ValueError, match="axis_magnitude must have 4 entries"):
        Perturber(AugmentConfig(enabled=True, axis_magnitude=[0.5, 0.5]), -np.ones(4), np.ones(4))
    with pytest.raises(ValueError, match="axis_magnitude must be null or a list"):
        AugmentConfig(axis_magnitude=[0.5, -1.0])


def test_reset_options_must_be_a_list_of_dicts():
    with pytest.raises(ValueError, match="env.reset_options"):
        parse_config([str(RECIPE), "--env.reset_options=[]"])


def test_forest_expert_is_the_recording_pilot():
    from guardian_policy.envs.forest.expert import ForestExpert
    from guardian_policy.pilots import make_pilot

    env = gym.make("guardian_policy/ForestTarget-v0", resolution=(9, 16), max_speed=(2.0, 1.0, 1.0))
    pilot = make_pilot("expert", env)
    assert isinstance(pilot, ForestExpert)
    np.testing.assert_allclose(pilot.max_speed, [2.0, 1.0, 1.0])  # the env's scaling

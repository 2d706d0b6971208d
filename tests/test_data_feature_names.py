"""Feature names as LeRobot reads them: a recording gives LeRobot one VISUAL image and one
ACTION (the float copy and the applied action stay untyped under ``complementary_info.``),
and datasets recorded under the older names (``observation.<image>``, ``action.applied``)
still load, replay, train and resume with the same content."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from lerobot.configs.types import FeatureType
from lerobot.datasets.utils import dataset_to_policy_features

from guardian_policy.data import features as F
from guardian_policy.data.loading import load_frames, open_dataset, read_columns
from guardian_policy.recording.recorder import Recorder, make_env, record_to
from guardian_policy.recording.replay import replay_episode
from guardian_policy.recording.toy import toy_record_config

SMALL = Path(__file__).resolve().parents[1] / "datasets" / "canyon_expert_small"
SEEDS = [3, 4]


class ToyConfig:
    image_shape = (3, 12, 16)
    action_dim = 2


def _record_legacy(root: Path) -> None:
    """The toy env recorded as the package recorded before: legacy feature names."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from guardian_policy.data.durable import one_file_per_episode
    from guardian_policy.data.metadata import write_recording_meta
    from guardian_policy.pilots import make_pilot
    from guardian_policy.recording.recorder import config_dict

    cfg = toy_record_config(str(root), episodes=len(SEEDS), max_steps=15, seed=SEEDS[0])
    env = make_env(cfg.env)
    try:
        feats = F.make_features(env.observation_space, env.action_space, image_key="camera",
                                state_names=cfg.env.state_names, legacy_names=True)
        ds = LeRobotDataset.create("local/toy", fps=20, features=feats, root=root, use_videos=False)
        one_file_per_episode(ds)
        write_recording_meta(root, {"config": config_dict(cfg), "seeds": SEEDS})
        # the recorder writes the names of the dataset it is given
        Recorder(cfg, env, make_pilot("toy", env), ds).run(SEEDS)
    finally:
        env.close()


@pytest.fixture(scope="module")
def pair(tmp_path_factory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("names")
    new, old = base / "new", base / "old"
    record_to(toy_record_config(str(new), episodes=len(SEEDS), max_steps=15, seed=SEEDS[0]),
              new, SEEDS)
    _record_legacy(old)
    return new, old


def _typed(features: dict) -> dict[FeatureType, list[str]]:
    out: dict[FeatureType, list[str]] = {}
    for key, ft in dataset_to_policy_features(features).items():
        out.setdefault(ft.type, []).append(key)
    return out


def test_lerobot_types_one_image_and_one_action(pair) -> None:
    new, old = pair
    features = open_dataset(new).meta.features
    assert "complementary_info.camera_float" in features
    assert "complementary_info.applied_action" in features
    typed = _typed(features)
    assert typed[FeatureType.ACTION] == ["action"]
    assert typed[FeatureType.VISUAL] == ["observation.images.camera"]
    assert sorted(typed[FeatureType.STATE]) == ["observation.gaze", "observation.state"]
    # what the older names gave LeRobot: the float copy as state, a second action output
    typed_old = _typed(open_dataset(old).meta.features)
    assert sorted(typed_old[FeatureType.ACTION]) == ["action", "action.applied"]
    assert "observation.camera" in typed_old[FeatureType.STATE]


def test_old_and_new_names_hold_the_same_frames(pair) -> None:
    new, old = pair
    a, b = load_frames(new, ToyConfig, image_name="camera"), load_frames(old, ToyConfig,
                                                                          image_name="camera")
    assert a.observation_feature == "complementary_info.camera_float"
    assert b.observation_feature == "observation.camera"
    np.testing.assert_array_equal(a.columns[a.observation_feature], b.columns[b.observation_feature])
    np.testing.assert_array_equal(a.columns["action"], b.columns["action"])
    applied_new = read_columns(open_dataset(new), [F.applied_action_feature(open_dataset(new).meta.features)])
    applied_old = read_columns(open_dataset(old), [F.applied_action_feature(open_dataset(old).meta.features)])
    np.testing.assert_array_equal(*applied_new.values(), *applied_old.values())
    for root in (new, old):
        out = replay_episode(root, 1)
        assert out["max_image_error"] == 0.0 and out["same_end"]


def test_the_plugin_keeps_the_image_and_action_of_either_naming(pair) -> None:
    from guardian_policy.lerobot import GuardianLeRobotConfig

    for root in pair:
        features = dataset_to_policy_features(open_dataset(root).meta.features)
        outputs = {k: f for k, f in features.items() if f.type is FeatureType.ACTION}
        inputs = {k: f for k, f in features.items() if k not in outputs}
        cfg = GuardianLeRobotConfig(device="cpu", hidden_size=8, input_features=inputs,
                                    output_features=outputs)
        cfg.validate_features()
        assert list(cfg.input_features) == ["observation.images.camera"]
        assert list(cfg.output_features) == ["action"]


def test_a_resumed_legacy_recording_keeps_its_names(pair, tmp_path) -> None:
    import shutil

    _, old = pair
    root = tmp_path / "old"
    shutil.copytree(old, root)
    ds = open_dataset(root)
    assert F.uses_legacy_names(ds.meta.features)
    env = gym.make("guardian_policy.recording.toy:guardian_policy/ToyImage-v0", max_steps=15)
    frame = F.build_frame(env.reset(seed=0)[0], image_key="camera", state_key="state",
                          float_copy=True, label=np.zeros(2), applied=np.zeros(2),
                          gaze=np.zeros(3), reward=0.0, done=False, crash=False, caught=False,
                          intervention=False, perturbed=False, task="toy", legacy_names=True)
    env.close()
    assert set(frame) - {"task"} == set(ds.meta.features) - {
        "timestamp", "frame_index", "episode_index", "index", "task_index"}


@pytest.mark.skipif(not (SMALL / "meta" / "info.json").is_file(), reason="no small dataset")
def test_the_shipped_dataset_faces_lerobot_as_intended() -> None:
    import json

    features = json.loads((SMALL / "meta" / "info.json").read_text())["features"]
    typed = _typed(features)
    assert typed[FeatureType.ACTION] == ["action"]
    assert typed[FeatureType.VISUAL] == ["observation.images.raycast"]
    assert "complementary_info.raycast_float" not in dataset_to_policy_features(features)

"""FlightRecorder (the play app's recorder): sessions append to one dataset, labels and
flags are stored, an empty session leaves nothing."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from guardian_policy.data.loading import open_dataset
from guardian_policy.data.metadata import read_episode_meta
from guardian_policy.recording.live_recording import FlightRecorder
from guardian_policy.recording.toy import TOY_ID


def _session(root, seed, steps):
    env = gym.make(TOY_ID, max_steps=50)
    rec = FlightRecorder(root, env, fps=20, pilot_name="human", image_key="camera")
    obs, info = env.reset(seed=seed)
    rec.start_episode(seed, info)
    for t in range(steps):
        applied = np.array([0.1, -0.1], np.float32)
        nxt, reward, term, trunc, info = env.step(applied)
        rec.add_frame(
            obs,
            applied,
            info,
            pilot_action=np.zeros(2, np.float32),
            gaze=(t / 20, 0.4, 0.6, True),
            intervention=float(t % 2),
            reward=reward,
        )
        obs = nxt
    assert rec.finish(keep=True) == 1
    with pytest.raises(RuntimeError, match="finished"):
        rec.start_episode(seed)


def test_sessions_append_and_store_labels(tmp_path):
    root = tmp_path / "human"
    _session(root, 3, 6)
    _session(root, 4, 4)  # resumes the dataset
    ds = open_dataset(root)
    assert ds.meta.total_episodes == 2 and ds.num_frames == 10
    c = ds.hf_dataset.with_format("numpy")[:]
    assert (c["action"] == 0).all() and np.allclose(c["complementary_info.applied_action"], [0.1, -0.1])
    np.testing.assert_array_equal(c["intervention"], [0, 1, 0, 1, 0, 1, 0, 1, 0, 1])
    np.testing.assert_array_equal(np.flatnonzero(c["next.done"]), [5, 9])
    np.testing.assert_allclose(c["observation.gaze"][0], [0.4, 0.6, 1.0])
    assert [m["seed"] for m in read_episode_meta(root)] == [3, 4]


def test_empty_session_leaves_no_folder(tmp_path):
    env = gym.make(TOY_ID)
    rec = FlightRecorder(tmp_path / "none", env, fps=20, image_key="camera")
    rec.start_episode(0)
    assert rec.finish(keep=True) == 0
    assert not (tmp_path / "none").exists()

"""A recorder killed mid-episode (SIGINT, SIGTERM) leaves a dataset that loads with exactly
the completed episodes; the partial one is dropped and said so."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from guardian_policy.data.loading import load_frames, open_dataset
from guardian_policy.data.metadata import EPISODES_META, read_episode_meta
from guardian_policy.data.toy import TOY_ID

REPO = Path(__file__).resolve().parents[1]
STEPS = 20


class _Cfg:
    image_shape = (3, 12, 16)
    action_dim = 2


def _start(root: Path) -> subprocess.Popen:
    # 20 steps x 25 ms = 0.5 s per episode: a signal sent right after an episode is saved
    # lands inside the next one.
    args = [
        f"--env.id={TOY_ID}",
        "--env.image_key=camera",
        "--pilot.name=toy",
        f"--env.kwargs={{max_steps: {STEPS}, step_sleep: 0.025}}",
        "--episodes=100",
        f"--dataset.root={root}",
        "--progress=false",
    ]
    code = "import sys; from guardian_policy.data.record import main; sys.exit(main(sys.argv[1:]))"
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "PYTHONPATH": str(REPO)}
    return subprocess.Popen(
        [sys.executable, "-c", code, *args],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _episodes_written(root: Path) -> int:
    path = root / EPISODES_META
    return len(path.read_text().splitlines()) if path.exists() else 0


def test_sigint_and_sigterm_keep_completed_episodes(tmp_path):
    roots = {signal.SIGINT: tmp_path / "int", signal.SIGTERM: tmp_path / "term"}
    procs = {s: _start(r) for s, r in roots.items()}  # both at once: the test takes one startup
    sent: dict[int, bool] = dict.fromkeys(procs, False)
    deadline = time.monotonic() + 60
    while not all(sent.values()) and time.monotonic() < deadline:
        for s, p in procs.items():
            if not sent[s] and _episodes_written(roots[s]) >= 2:
                time.sleep(0.1)  # into the third episode
                p.send_signal(s)
                sent[s] = True
            if p.poll() is not None and not sent[s]:
                pytest.fail(f"recorder exited early: {p.communicate()[1][-2000:]}")
        time.sleep(0.01)
    assert all(sent.values()), "recorders never completed two episodes"
    for s, p in procs.items():
        _, err = p.communicate(timeout=30)
        root = roots[s]
        assert p.returncode == 130, err[-2000:]
        assert f"{signal.Signals(s).name} received" in err
        assert "dropped the partial episode" in err
        meta = read_episode_meta(root)
        n = len(meta)
        assert n >= 2
        ds = open_dataset(root)
        assert ds.meta.total_episodes == n and ds.num_frames == n * STEPS
        frames = load_frames(root, _Cfg, image_name="camera")
        assert sorted(frames.episodes) == list(range(n))
        assert all(e - s == STEPS for s, e in frames.episodes.values())
        assert [m["length"] for m in meta] == [STEPS] * n
        assert not (root / "images").exists()


def test_stop_before_any_episode_leaves_no_folder(tmp_path):
    from guardian_policy.data.recorder import StopRequest, record_to
    from guardian_policy.data.toy import toy_record_config

    root = tmp_path / "empty"
    cfg = toy_record_config(str(root), episodes=2)
    original = StopRequest.__enter__

    def stop_at_once(self):
        out = original(self)
        self.signum = signal.SIGINT
        return out

    StopRequest.__enter__ = stop_at_once
    try:
        summary = record_to(cfg, root, [0, 1])
    finally:
        StopRequest.__enter__ = original
    assert summary.episodes == 0 and summary.interrupted
    assert not root.exists()

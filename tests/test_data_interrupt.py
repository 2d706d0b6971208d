"""A recorder stopped mid-episode (SIGINT, SIGTERM) leaves a dataset that loads with exactly
the completed episodes; the partial one is dropped and said so. One killed outright
(SIGKILL: the OOM killer, a power cut) keeps every completed episode too, and the same
command run again repairs and resumes it; a killed parallel recording's workers stop with
their parent, and the rerun completes and merges their parts."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from guardian_policy.data.durable import read_commit
from guardian_policy.data.loading import load_frames, open_dataset
from guardian_policy.data.metadata import EPISODES_META, read_episode_meta
from guardian_policy.recording.toy import TOY_ID

REPO = Path(__file__).resolve().parents[1]
STEPS = 20


class _Cfg:
    image_shape = (3, 12, 16)
    action_dim = 2


def _args(root: Path, episodes: int = 100, *extra: str) -> list[str]:
    # 20 steps x 25 ms = 0.5 s per episode: a signal sent right after an episode is saved
    # lands inside the next one.
    return [
        f"--env.id={TOY_ID}",
        "--env.image_key=camera",
        "--pilot.name=toy",
        f"--env.kwargs={{max_steps: {STEPS}, step_sleep: 0.025}}",
        f"--episodes={episodes}",
        f"--dataset.root={root}",
        "--progress=false",
        *extra,
    ]


def _start(root: Path, episodes: int = 100, *extra: str, before: str = "") -> subprocess.Popen:
    args = _args(root, episodes, *extra)
    code = (f"import sys\n{before}\n"
            "from guardian_policy.recording.record import main; sys.exit(main(sys.argv[1:]))")
    # the Arrow copies LeRobot makes when it opens a dataset stay out of ~/.cache
    cache = str(root.parent / "hf_cache")
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "PYTHONPATH": str(REPO), "HF_DATASETS_CACHE": cache}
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
    # each recorder gets its own clock: a sleep for one would delay the other's signal
    # past the end of its third episode
    due: dict[int, float] = {}
    deadline = time.monotonic() + 60
    while not all(sent.values()) and time.monotonic() < deadline:
        now = time.monotonic()
        for s, p in procs.items():
            if s not in due and _episodes_written(roots[s]) >= 2:
                # into the third episode: it lasts at least 0.5 s (sleeps only grow under
                # load), and half of that leaves the second one's commit time to finish
                due[s] = now + 0.25
            if not sent[s] and s in due and now >= due[s]:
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
    from guardian_policy.recording.recorder import StopRequest, record_to
    from guardian_policy.recording.toy import toy_record_config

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


def _committed(root: Path) -> int:
    commit = read_commit(root) if (root / "meta").is_dir() else None
    return commit["episodes"] if commit else 0


def _wait(cond, what: str, procs=(), timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        for p in procs:
            if p.poll() is not None:
                pytest.fail(f"{what}: the recorder exited early: {p.communicate()[1][-2000:]}")
        if time.monotonic() > deadline:
            pytest.fail(f"{what}: timed out")
        time.sleep(0.02)


# the worst moment: the episode's parquet written without footer, info.json counting it,
# its metadata line appended, the commit not yet made
_KILL_IN_COMMIT = """
import os, signal
import guardian_policy.recording.recorder as recorder
_commit = recorder.commit_episode
def _die_in_third(ds):
    if ds.meta.total_episodes == 3:
        os.kill(os.getpid(), signal.SIGKILL)
    _commit(ds)
recorder.commit_episode = _die_in_third
"""


def test_sigkill_keeps_completed_episodes_and_rerun_resumes(tmp_path, capsys):
    """SIGKILL while flying: ``LeRobotDataset`` opens the folder as it is, with every
    completed episode. SIGKILL while an episode is being saved: the rerun removes that
    episode's files and restores the metadata. Either way the same command run again
    completes the recording, seeds in order."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from guardian_policy.data.loading import DatasetFileError, verify_files
    from guardian_policy.recording.record import main

    flying, saving = tmp_path / "flying", tmp_path / "saving"
    procs = {flying: _start(flying, 4), saving: _start(saving, 4, before=_KILL_IN_COMMIT)}
    _wait(lambda: _committed(flying) >= 2, "two committed episodes", [procs[flying]])
    time.sleep(0.1)  # into the next episode
    procs[flying].send_signal(signal.SIGKILL)
    for p in procs.values():
        p.communicate(timeout=60)
        assert p.returncode == -signal.SIGKILL
    n = _committed(flying)
    ds = LeRobotDataset("local/flying", root=flying)
    assert ds.meta.total_episodes == n >= 2 and ds.num_frames == n * STEPS
    with pytest.raises(DatasetFileError, match="lists 2 episodes, meta/info.json says 3"):
        verify_files(saving)  # what LeRobot would trip over

    for root, kept in ((flying, n), (saving, 2)):
        assert main(_args(root, 4)) == 0
        err = capsys.readouterr().err
        assert f"kept {kept} completed episodes" in err and "resuming: recording" in err, err
        if root == saving:
            assert "removed the unfinished episode's files (data/chunk-000/file-002.parquet" in err
        meta = read_episode_meta(root)
        assert [m["seed"] for m in meta] == [0, 1, 2, 3]
        assert [m["episode_index"] for m in meta] == [0, 1, 2, 3]
        verify_files(root)
        frames = load_frames(root, _Cfg, image_name="camera")
        assert sorted(frames.episodes) == [0, 1, 2, 3]
        assert all(e - s == STEPS for s, e in frames.episodes.values())
        assert not (root / "images").exists()


def _children(pid: int) -> list[int]:
    """Pids of the multiprocessing workers (spawned interpreters) whose parent is ``pid``."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            cmd = (stat.parent / "cmdline").read_bytes()
        except (OSError, IndexError, ValueError):
            continue
        if ppid == pid and b"spawn_main" in cmd:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_sigkill_of_parallel_parent_stops_workers_and_rerun_merges(tmp_path, capsys, monkeypatch):
    from guardian_policy.recording.record import main

    monkeypatch.setenv("HF_DATASETS_CACHE", str(tmp_path / "hf_cache"))  # the rerun's workers

    root = tmp_path / "par"
    parts = tmp_path / ".par.parts"
    # seed blocks [0, 1] and [2]: the kill lands in worker 0's second episode, after
    # worker 1 has finished, so the rerun completes one part and merges both
    parent = _start(root, 3, "--workers=2")
    workers = [parts / "worker00", parts / "worker01"]
    pids: set[int] = set()

    def both_started() -> bool:
        pids.update(_children(parent.pid))
        return len(pids) == 2

    _wait(both_started, "two workers", [parent])
    _wait(lambda: all(_committed(w) >= 1 for w in workers), "a committed episode per worker",
          [parent])
    parent.send_signal(signal.SIGKILL)
    parent.communicate(timeout=30)
    deadline = time.monotonic() + 20
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(p) for p in pids), "the workers outlived their parent"
    assert (parts / "plan.json").is_file() and not root.exists()
    kept = sum(_committed(w) for w in workers)

    # another config does not touch the parts
    assert main(_args(root, 3, "--workers=2", "--max_steps=5")) == 2
    err = capsys.readouterr().err
    assert f"{parts} holds the parts of an interrupted parallel recording" in err, err
    assert "max_steps: None there, 5 here" in err and sum(_committed(w) for w in workers) == kept

    assert main(_args(root, 3, "--workers=2")) == 0
    err = capsys.readouterr().err
    assert "resuming the interrupted parallel recording" in err, err
    meta = read_episode_meta(root)
    assert [m["seed"] for m in meta] == [0, 1, 2]
    ds = open_dataset(root)
    assert ds.meta.total_episodes == 3 and ds.num_frames == 3 * STEPS
    assert not parts.exists()

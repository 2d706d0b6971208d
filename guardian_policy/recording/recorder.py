"""Record episodes of a pilot in a gymnasium env into a local LeRobot v3.0 dataset.

Never lose data: every completed episode is committed to disk when it completes
(:mod:`~guardian_policy.data.durable`), so a SIGKILL, an OOM kill or a power cut costs at
most the episode in flight, and the next ``record`` on the same root repairs the dataset
and resumes it. SIGINT (Ctrl-C) and SIGTERM only ask the recorder to stop; it checks
between env steps, drops the episode in progress (and says so), and ``finalize()`` s the
dataset. Signals that arrive while an episode is being saved wait for the save to finish."""

from __future__ import annotations

import dataclasses
import json
import shutil
import signal
import sys
import threading
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from guardian_policy import __version__
from guardian_policy.data import features as F
from guardian_policy.data.durable import (
    COMMIT_META,
    commit_episode,
    one_file_per_episode,
    read_commit,
    repair_recording,
)
from guardian_policy.data.loading import open_dataset
from guardian_policy.data.metadata import (
    EPISODES_META,
    append_episode_meta,
    read_recording_meta,
    to_jsonable,
    write_recording_meta,
)
from guardian_policy.data.video import VIDEO_BACKEND, quiet_encoder
from guardian_policy.envs.spec import image_entry
from guardian_policy.pilots.flight import FlightStopped, Transition, fly
from guardian_policy.pilots.registry import make_pilot, reset_pilot
from guardian_policy.recording.augment import Perturber
from guardian_policy.recording.config import EnvConfig, RecordConfig
from guardian_policy.utils.env_ids import check_env_id

ProgressFn = Callable[[dict[str, Any]], None]


class StopRequest:
    """Turns SIGINT / SIGTERM into a flag while active (main thread only), then restores.

    ``signum`` is the first signal received (None: none yet).
    """

    def __init__(self, signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM)) -> None:
        self.signals = tuple(signals)
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        if self.signum is None:
            self.signum = signum
            print(
                f"\n{signal.Signals(signum).name} received: stopping after this step, "
                "keeping the completed episodes.",
                file=sys.stderr,
                flush=True,
            )

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for s in self.signals:
                self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)
        self._old.clear()

    @property
    def requested(self) -> bool:
        return self.signum is not None


@dataclass
class RecordSummary:
    """What a recording produced."""

    root: str
    episodes: int
    frames: int
    crashes: int
    interrupted: bool
    dropped_frames: int
    """Frames of the partial episode dropped at an interruption (0: none)."""
    resumed_from: int = 0
    """Episodes the dataset already held when this recording resumed it (0: a new one)."""


def make_env(env_cfg: EnvConfig) -> gym.Env:
    """``gymnasium.make(env_cfg.id, **env_cfg.kwargs)``. An id may import only a trusted
    module (:func:`~guardian_policy.utils.env_ids.check_env_id`): recipes and dataset
    metadata are read from files."""
    check_env_id(env_cfg.id, name="env.id")
    try:
        return gym.make(env_cfg.id, **env_cfg.kwargs)
    except gym.error.Error as err:
        raise ValueError(f"env.id {env_cfg.id!r} cannot be made: {err}") from err


def env_fps(cfg: RecordConfig, env: gym.Env) -> int:
    fps = cfg.env.fps or env.metadata.get("render_fps") or env.unwrapped.metadata.get("render_fps")
    if not fps:
        raise ValueError(
            f"env.fps must be set: {cfg.env.id} has no metadata['render_fps']. Got None."
        )
    if abs(fps - round(fps)) > 1e-9:
        raise ValueError(
            f"env.fps must be an integer (LeRobot datasets have integer fps). Got {fps}."
        )
    return int(round(fps))


def reset_options(cfg: RecordConfig, seed: int) -> dict[str, Any] | None:
    """The ``env.reset`` options of the episode of ``seed`` (``cfg.env.reset_options``
    cycled by ``seed - cfg.seed``, so parallel workers and replays agree), or None."""
    schedule = cfg.env.reset_options
    if not schedule:
        return None
    return dict(schedule[(int(seed) - cfg.seed) % len(schedule)])


def _gaze(pilot: Any, t: float) -> np.ndarray:
    fn = getattr(pilot, "gaze", None)
    return F.gaze_vector(None if fn is None else fn(t))


class _LabelledPilot:
    """The recording's pilot as the flight loop sees it: it acts the applied command (the
    pilot's label, perturbed by the augmentation or replayed from a dataset) and keeps
    ``last`` = ``(label, perturbed, gaze)`` of that step for the frame."""

    def __init__(self, pilot: Any, perturber: Perturber, fps: float) -> None:
        self.pilot, self.perturber, self.fps = pilot, perturber, fps
        self.replayed = getattr(pilot, "replayed", None)
        self.step = 0
        self.last: tuple[np.ndarray, bool, np.ndarray] | None = None

    def reset(self, seed: int) -> None:
        reset_pilot(self.pilot, seed)
        self.perturber.reset(seed)
        self.step = 0

    def act(self, obs: Any, info: dict) -> np.ndarray:
        label = np.asarray(self.pilot.act(obs, info), dtype=np.float32)
        if self.replayed is not None:  # a dataset replay knows what was flown
            applied, perturbed = self.replayed()
        else:
            applied, perturbed = self.perturber(self.step, label, obs, info)
        self.last = (label, perturbed, _gaze(self.pilot, self.step / self.fps))
        self.step += 1
        return applied


class Recorder:
    """Flies ``pilot`` in ``env`` and writes each completed episode to ``dataset``.

    Args:
        cfg: the recording config (env keys, dataset task, augmentation, step cap).
        env: the env (Dict observation with ``cfg.env.image_key``).
        pilot: ``reset(seed)``, ``act(obs, info) -> (A,)``, optional ``gaze(t)``; a dataset
            replay (:class:`~guardian_policy.recording.replay.ReplayPilot`) also has
            ``replayed() -> (applied, perturbed)``, which then stands in for the perturber,
            and ``check_complete()``, called when the flight ends.
        dataset: a ``LeRobotDataset`` made by ``create`` with :func:`make_features`.
        progress: called with an event dict after every saved episode.
    """

    def __init__(
        self,
        cfg: RecordConfig,
        env: gym.Env,
        pilot: Any,
        dataset: Any,
        progress: ProgressFn | None = None,
    ) -> None:
        self.cfg, self.env, self.pilot, self.dataset = cfg, env, pilot, dataset
        self.progress = progress
        self.fps = dataset.fps
        space = env.action_space
        if callable(getattr(pilot, "replayed", None)) and cfg.augment.enabled:
            raise ValueError(
                "augment.enabled must be false with a dataset replay (pilot.name=replay): the "
                "source's own perturbations are replayed. Got true."
            )
        self.perturber = Perturber(cfg.augment, space.low, space.high, env, image_key=cfg.env.image_key)
        self.image_key = cfg.env.image_key
        self.img_ft = F.image_feature_key(self.image_key)
        # a resumed recording of an older dataset must write that dataset's names
        self.legacy_names = F.uses_legacy_names(dataset.meta.features)
        self.float_ft = (F.float_feature_key(self.image_key, legacy=self.legacy_names)
                         if cfg.dataset.float_copy else None)
        self.episodes = self.frames = self.crashes = 0

    def _frame(
        self, obs: dict, label, applied, perturbed, reward, done, info, caught, gaze
    ) -> dict:
        return F.build_frame(
            obs,
            image_key=self.image_key,
            state_key=self.cfg.env.state_key,
            float_copy=self.float_ft is not None,
            label=label,
            applied=applied,
            gaze=gaze,
            reward=reward,
            done=done,
            crash=bool(info.get("crash", False)),
            caught=caught,
            intervention=bool(info.get("intervention", False)),
            perturbed=perturbed,
            task=self.cfg.dataset.task or self.cfg.env.id.split(":", 1)[-1],
            legacy_names=self.legacy_names,
        )

    def episode(self, seed: int, stop: StopRequest) -> dict[str, Any] | None:
        """Fly and save one episode; None if a stop was requested before it ended (the
        partial episode is then dropped)."""
        env, pilot, ds = self.env, self.pilot, self.dataset
        options = reset_options(self.cfg, seed)
        labelled = _LabelledPilot(pilot, self.perturber, self.fps)
        cap = self.cfg.max_steps
        caught = [0]

        def add(t: Transition) -> None:
            if t.step == 0:
                caught[0] = int(t.info.get("waypoints_caught", 0))  # the reset's count
            caught_now = int(t.next_info.get("waypoints_caught", caught[0]))
            done = t.terminated or t.truncated or (cap is not None and t.step + 1 >= cap)
            label, perturbed, gaze = labelled.last
            ds.add_frame(self._frame(t.observation, label, t.action, perturbed, t.reward, done, t.next_info,
                                     caught_now > caught[0], gaze))
            caught[0] = caught_now

        try:
            record, _ = fly(labelled, env, seed, options=options, max_steps=cap,
                            should_stop=lambda: stop.requested, on_step=add)
        except FlightStopped:
            return None
        if callable(getattr(pilot, "check_complete", None)):
            pilot.check_complete()  # a replay that ends early has departed from its source
        ds.save_episode()
        index = ds.meta.total_episodes - 1
        meta = {
            "episode_index": index,
            "seed": int(seed),
            "length": record["steps"],
            "crash": record["crash"],
            "crash_cause": record["crash_cause"],
            "success": bool(record.get("success", False)),
            "waypoints_caught": caught[0],
            "options": options,
            "return": record["reward"],
            "pilot": dataclasses.asdict(self.cfg.pilot),
            "env": dataclasses.asdict(self.cfg.env),
            "augment": dataclasses.asdict(self.cfg.augment),
            "max_steps": cap,
        }
        # our line first: a kill before the commit leaves one line too many, which the
        # repair drops; the other order would leave a committed episode without its line
        append_episode_meta(ds.root, meta)
        commit_episode(ds)
        self.episodes += 1
        self.frames += record["steps"]
        self.crashes += int(meta["crash"])
        return meta

    def run(self, seeds: Sequence[int]) -> RecordSummary:
        """Record one episode per seed; stop cleanly on SIGINT / SIGTERM."""
        ds = self.dataset
        dropped = 0
        with StopRequest() as stop, warnings.catch_warnings():
            # LeRobot's histogram of bool flags warns once per flag and episode.
            warnings.filterwarnings("ignore", "Converting input from bool", RuntimeWarning)
            # datasets converts the (1,)-shaped scalar features with float(array).
            warnings.filterwarnings(
                "ignore", "Conversion of an array with ndim > 0", DeprecationWarning
            )
            try:
                for seed in seeds:
                    record = self.episode(int(seed), stop)
                    if record is None:
                        break
                    if self.progress is not None:
                        self.progress(
                            {
                                "event": "episode",
                                "frames": record["length"],
                                "crash": record["crash"],
                            }
                        )
            finally:
                buf = ds.episode_buffer
                if buf is not None and buf.get("size", 0) > 0:
                    dropped = int(buf["size"])
                    ds.clear_episode_buffer()
                    print(
                        f"dropped the partial episode {self.episodes} ({dropped} frames "
                        "recorded before the stop); it is not in the dataset.",
                        file=sys.stderr,
                        flush=True,
                    )
                ds.finalize()
                # Temporary PNGs of images live under images/ until an episode is saved.
                shutil.rmtree(Path(ds.root) / "images", ignore_errors=True)
        return RecordSummary(
            str(ds.root), self.episodes, self.frames, self.crashes, stop.requested, dropped
        )


def _build(cfg: RecordConfig) -> tuple[gym.Env, Any, dict, int]:
    """The env, the pilot, the LeRobot features and the fps ``cfg`` asks for (every check a
    recording makes before it writes anything); the caller closes the env."""
    env = make_env(cfg.env)
    cfg.fill_from_env_spec()  # a user's module registered its record as gym.make imported it
    try:
        cfg.env.image_key = image_entry(env.observation_space, cfg.env.image_key, cfg.env.id)
        pilot = make_pilot(cfg.pilot.name, env, profile=cfg.pilot.profile, **cfg.pilot.kwargs)
        feats = F.make_features(
            env.observation_space,
            env.action_space,
            image_key=cfg.env.image_key,
            state_key=cfg.env.state_key,
            state_names=cfg.env.state_names,
            action_names=cfg.env.action_names,
            float_copy=cfg.dataset.float_copy,
            video=cfg.dataset.video,
        )
        return env, pilot, feats, env_fps(cfg, env)
    except BaseException:
        env.close()
        raise


def check_recordable(cfg: RecordConfig) -> None:
    """Build the env, the pilot and the features ``cfg`` names, then close them: raises
    what a recording of ``cfg`` would raise before writing anything."""
    env, *_ = _build(cfg)
    env.close()


def remove_for_overwrite(path: Path) -> None:
    """``dataset.overwrite``: delete ``path`` (if it exists), saying so."""
    if path.exists():
        print(f"dataset.overwrite: removing {path}.", file=sys.stderr, flush=True)
        shutil.rmtree(path)


def record_to(
    cfg: RecordConfig,
    root: str | Path,
    seeds: Sequence[int],
    progress: ProgressFn | None = None,
    *,
    overwrite: bool = False,
) -> RecordSummary:
    """Record ``seeds`` into the dataset at ``root``; each episode is committed to disk as
    it completes (:mod:`~guardian_policy.data.durable`).

    A missing ``root`` is created. An existing one is

    - replaced with ``overwrite``, once the env, the pilot and the features are built (a
      bad config leaves the old dataset alone);
    - resumed when it holds an unfinished recording of the same config (interrupted, or
      killed): repaired to its last committed episode, then the seeds it lacks are
      recorded after its episodes;
    - refused otherwise (FileExistsError saying why, and the choices).

    A recording that completes no episode leaves no folder (an empty LeRobot dataset
    cannot be loaded).
    """
    # LeRobot loads only when a dataset is opened or written
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    # Hugging Face datasets loads only with a dataset
    import datasets
    datasets.disable_progress_bars()
    root = Path(root)
    seeds = [int(s) for s in seeds]
    env, pilot, feats, fps = _build(cfg)
    try:
        todo, done = seeds, []
        if root.exists() and overwrite:
            remove_for_overwrite(root)
        elif root.exists():
            todo, done = resume_plan(cfg, root, seeds)
            if not todo:
                raise FileExistsError(
                    f"dataset.root {str(root)!r} already exists and holds all {len(done)} "
                    "requested episodes. Choose another root, ask for more --episodes, or pass "
                    "--dataset.overwrite=true."
                )
            repair = repair_recording(root)
            if repair.episodes == 0:
                print(f"{root}: the killed recording had completed no episode; starting it "
                      "again.", file=sys.stderr, flush=True)
                shutil.rmtree(root)
            else:
                print(f"{repair.message()}\nresuming: recording {len(todo)} more episodes "
                      f"(seeds {_seed_span(todo)}) after them.", file=sys.stderr, flush=True)
        if cfg.dataset.video:
            quiet_encoder()
        if root.exists():
            ds = open_dataset(root, repo_id=cfg.dataset.repo_id, vcodec=cfg.dataset.vcodec)
            datasets.disable_progress_bars()  # LeRobot's loader turns them back on
        else:
            ds = LeRobotDataset.create(
                cfg.dataset.repo_id,
                fps=fps,
                features=feats,
                root=root,
                robot_type=cfg.dataset.robot_type,
                use_videos=cfg.dataset.video,
                vcodec=cfg.dataset.vcodec,
                video_backend=VIDEO_BACKEND,
            )
            one_file_per_episode(ds)
        try:
            write_recording_meta(
                root,
                {"config": config_dict(cfg), "seeds": done + todo, "version": _version()},
            )
            summary = Recorder(cfg, env, pilot, ds, progress).run(todo)
            summary.resumed_from = len(done)
        except BaseException:
            # an error (or a signal before the recorder took over): keep completed
            # episodes, leave no empty dataset behind
            if ds.meta.total_episodes == 0:
                shutil.rmtree(root, ignore_errors=True)
            raise
    finally:
        env.close()
    if ds.meta.total_episodes == 0:
        shutil.rmtree(root, ignore_errors=True)
        print(
            f"no episode was completed; removed the empty dataset folder {root}.",
            file=sys.stderr,
            flush=True,
        )
    return summary


#: config fields a resumed recording may change (how it runs, not what it records)
RESUMABLE_FIELDS = ("episodes", "seed", "workers", "progress", "dataset.root", "dataset.overwrite")


def _flat(config: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in config.items():
        if isinstance(v, dict) and k in ("env", "pilot", "dataset", "augment"):
            out.update({f"{k}.{k2}": v2 for k2, v2 in v.items()})
        else:
            out[k] = v
    return out


def config_differences(stored: dict[str, Any], cfg: RecordConfig) -> str:
    """The fields (other than :data:`RESUMABLE_FIELDS`) in which ``cfg`` differs from a
    recording's stored config, as ``"field: stored there, cfg's here; ..."`` ("" if none)."""
    theirs = _flat(stored)
    ours = _flat(config_dict(cfg))
    differ = [k for k in sorted(set(theirs) | set(ours))
              if k not in RESUMABLE_FIELDS and theirs.get(k) != ours.get(k)]
    return "; ".join(f"{k}: {theirs.get(k)!r} there, {ours.get(k)!r} here" for k in differ[:4])


def _seed_span(seeds: Sequence[int]) -> str:
    if len(seeds) > 2 and list(seeds) == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}..{seeds[-1]}"
    return ", ".join(map(str, seeds[:8])) + (" ..." if len(seeds) > 8 else "")


def resume_plan(cfg: RecordConfig, root: str | Path, seeds: Sequence[int]) -> tuple[list[int], list[int]]:
    """``(todo, done)``: the ``seeds`` still to record into the existing recording at
    ``root``, and the seeds of its committed episodes (in dataset order). Reads only.

    Raises:
        FileExistsError: ``root`` holds no recording of ``guardian-policy record``, one of
            another config (naming the fields that differ), or seeds outside ``seeds``.
    """
    root = Path(root)
    rec = read_recording_meta(root)
    choices = "Choose another root or pass --dataset.overwrite=true to replace it."
    if rec is None or "config" not in rec:
        raise FileExistsError(
            f"dataset.root {str(root)!r} already exists and holds no recording of "
            f"guardian-policy record to resume. {choices}"
        )
    differ = config_differences(rec["config"], cfg)
    if differ:
        raise FileExistsError(
            f"dataset.root {str(root)!r} already exists and holds a recording of another "
            f"config ({differ}); only its own config resumes it. {choices}"
        )
    commit = read_commit(root)
    if commit is None and any((root / "meta" / "episodes").glob("*/*.parquet")):
        # saved episodes but no commit point: written by an older recorder, whose
        # episodes a repair cannot tell apart
        raise FileExistsError(
            f"dataset.root {str(root)!r} already exists and holds a recording without "
            f"{COMMIT_META} (an older version's) that cannot be resumed. {choices}"
        )
    n = int(commit["episodes"]) if commit else 0
    path = root / EPISODES_META
    lines = path.read_text().splitlines()[:n] if path.is_file() else []
    done = [int(json.loads(line)["seed"]) for line in lines]
    stray = sorted(set(done) - set(seeds))
    if stray:
        raise FileExistsError(
            f"dataset.root {str(root)!r} already exists and holds episodes of seeds "
            f"{_seed_span(stray)}, which this recording does not ask for (seed={cfg.seed}, "
            f"episodes={cfg.episodes}). {choices}"
        )
    return [s for s in seeds if s not in set(done)], done


def config_dict(cfg: RecordConfig) -> dict[str, Any]:
    """``cfg`` as the nested dict stored in ``meta/guardian_recording.json``."""
    return json.loads(json.dumps(dataclasses.asdict(cfg), default=to_jsonable))


def _version() -> str:
    return __version__

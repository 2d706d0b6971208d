"""Record flights that someone else's loop drives (``guardian-policy play``: a human, a
guardian flying along) into the same LeRobot features as the recorder.

The caller owns the loop: :meth:`FlightRecorder.start_episode`, one
:meth:`FlightRecorder.add_frame` per step (the observation the pilot saw, the applied
action, the step's ``info``), then :meth:`FlightRecorder.finish`. One recorder records
one session (``finish`` finalizes the dataset); a folder that already holds a dataset is
resumed by the next recorder (new episodes are appended), so sessions can fill one dataset.
Each kept episode is committed to disk when it is saved (:mod:`~guardian_policy.data.durable`):
a session killed while saving is repaired to its last kept episode by the next recorder.

Example::

    rec = FlightRecorder("data_local/human", env, fps=20, pilot_name="human")
    rec.start_episode(seed)
    ...  # each step: rec.add_frame(obs, applied, info, pilot_action=u_R, gaze=g, intervention=I)
    rec.finish(keep=True)
"""

from __future__ import annotations

import shutil
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from guardian_policy.data import features as F
from guardian_policy.data.durable import commit_episode, one_file_per_episode, repair_recording
from guardian_policy.data.loading import open_dataset
from guardian_policy.data.metadata import append_episode_meta, write_recording_meta
from guardian_policy.envs.canyon.spec import IMAGE_KEY as CANYON_IMAGE_KEY
from guardian_policy.envs.spec import find_env_spec, made_env_id


class FlightRecorder:
    """Append externally driven episodes to a local LeRobot dataset.

    Args:
        root: dataset folder (created, or resumed if it holds a dataset).
        env: the env flown (its Dict observation space gives the features).
        fps: control rate (the dataset's fps).

    Keyword Args:
        pilot_name: stored in each episode's metadata.
        image_key, state_key: entries of the observation.
        task: LeRobot task string (None: the env's ``EnvSpec.task``, else its id).
        float_copy: store the lossless float32 image too.
        repo_id: LeRobot repo id (a name only).
    """

    def __init__(
        self,
        root: str | Path,
        env: Any,
        fps: int,
        *,
        pilot_name: str = "human",
        image_key: str = CANYON_IMAGE_KEY,
        state_key: str | None = "state",
        task: str | None = None,
        float_copy: bool = True,
        repo_id: str | None = None,
    ) -> None:
        # LeRobot loads only when a dataset is opened or written
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        # Hugging Face datasets loads only with a dataset
        import datasets
        if int(fps) != fps or fps < 1:
            raise ValueError(f"fps must be a positive integer. Got {fps}.")
        datasets.disable_progress_bars()
        self.root = Path(root)
        env_id = made_env_id(env)
        spec = find_env_spec(env_id)
        self.env, self.pilot_name = env, pilot_name
        self.task = task if task is not None else (spec.task if spec is not None and spec.task
                                                   else env_id or type(env).__name__)
        self.image_key, self.state_key = image_key, state_key
        repo_id = repo_id or f"local/{self.root.name}"
        feats = F.make_features(
            env.observation_space,
            env.action_space,
            image_key=image_key,
            state_key=state_key,
            float_copy=float_copy,
        )
        if (self.root / "meta" / "info.json").exists():
            repair = repair_recording(self.root)  # a session killed while saving
            if repair.changed:
                print(repair.message(), file=sys.stderr)
            self.dataset = open_dataset(self.root, repo_id=repo_id)
            have = {k: v for k, v in self.dataset.meta.features.items() if k in feats}
            want = {k: {**v, "shape": list(v["shape"])} for k, v in feats.items()}
            have = {k: {**v, "shape": list(v["shape"])} for k, v in have.items()}
            if have != want or int(self.dataset.fps) != int(fps):
                raise ValueError(
                    f"root {str(self.root)!r} holds a dataset with other features or fps; "
                    "record into a new folder."
                )
        else:
            self.dataset = LeRobotDataset.create(
                repo_id, fps=int(fps), features=feats, root=self.root, use_videos=False
            )
            one_file_per_episode(self.dataset)
            write_recording_meta(self.root, {"recorder": "FlightRecorder", "pilot": pilot_name})
        self.float_copy = float_copy
        self.fps = int(fps)
        self._seed: int | None = None
        self._frames = 0
        self._caught = 0
        self._ret = 0.0
        self._last_info: dict = {}
        self._closed = False

    def start_episode(self, seed: int | None, info: dict | None = None) -> None:
        """Begin an episode flown from ``env.reset(seed=seed)``."""
        if self._closed:
            raise RuntimeError(
                "this FlightRecorder is finished; make a new one on the same root to append."
            )
        if self._frames:
            raise RuntimeError(
                "start_episode called with an unfinished episode; call finish first."
            )
        self._seed = None if seed is None else int(seed)
        self._caught = int((info or {}).get("waypoints_caught", 0))
        self._ret, self._last_info = 0.0, {}

    def add_frame(
        self,
        observation: dict,
        action: Any,
        info: dict,
        *,
        pilot_action: Any = None,
        gaze: Any = None,
        intervention: float | bool = False,
        reward: float = 0.0,
        perturbed: bool = False,
    ) -> None:
        """One step: the observation the pilot saw, the applied action (A,), the step's info.

        ``pilot_action`` is the label (the pilot's own command; default: ``action``),
        ``gaze`` a sample ``(t, x, y, valid)`` or None, ``intervention`` > 0.5 or True
        when the guardian flew this step.
        """
        caught = int(info.get("waypoints_caught", self._caught))
        frame = F.build_frame(
            observation,
            image_key=self.image_key,
            state_key=self.state_key,
            float_copy=self.float_copy,
            label=action if pilot_action is None else pilot_action,
            applied=action,
            gaze=F.gaze_vector(gaze),
            reward=float(reward),
            done=False,  # the last frame is marked in finish()
            crash=bool(info.get("crash", False)),
            caught=caught > self._caught,
            intervention=float(intervention) > 0.5,
            perturbed=perturbed,
            task=self.task,
        )
        self.dataset.add_frame(frame)
        self._caught, self._ret, self._last_info = caught, self._ret + float(reward), info
        self._frames += 1

    def finish(self, keep: bool = True) -> int:
        """Save (``keep``) or drop the episode, then finalize; returns the episodes saved.

        The dataset stays loadable after every call; a folder left with no episode is
        removed.
        """
        ds = self.dataset
        saved = 0
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "Converting input from bool", RuntimeWarning)
            warnings.filterwarnings("ignore", "Conversion of an array", DeprecationWarning)
            if keep and self._frames:
                ds.episode_buffer[F.DONE][-1] = np.array([True])
                ds.save_episode()
                info = self._last_info
                append_episode_meta(
                    self.root,
                    {
                        "episode_index": ds.meta.total_episodes - 1,
                        "seed": self._seed,
                        "length": self._frames,
                        "crash": bool(info.get("crash", False)),
                        "crash_cause": str(info.get("crash_cause", "")),
                        "waypoints_caught": self._caught,
                        "return": self._ret,
                        "pilot": {"name": self.pilot_name, "profile": None, "kwargs": {}},
                        "env": _env_meta(self.env, self.image_key, self.state_key, self.fps),
                        "augment": {"enabled": False},
                        "max_steps": None,
                    },
                )
                commit_episode(ds)
                saved = 1
            elif self._frames:
                ds.clear_episode_buffer()
                print(f"dropped the episode in progress ({self._frames} frames).", file=sys.stderr)
        ds.finalize()
        shutil.rmtree(self.root / "images", ignore_errors=True)
        # LeRobot cannot write again after finalize() without reopening the dataset
        self._frames, self._closed = 0, True
        if ds.meta.total_episodes == 0:
            shutil.rmtree(self.root, ignore_errors=True)
        return saved


def _env_meta(env: Any, image_key: str, state_key: str | None, fps: int) -> dict:
    spec = getattr(env, "spec", None) or getattr(getattr(env, "unwrapped", None), "spec", None)
    return {
        "id": getattr(spec, "id", None),
        "kwargs": dict(getattr(spec, "kwargs", {}) or {}),
        "image_key": image_key,
        "state_key": state_key,
        "state_names": None,
        "fps": fps,
    }

"""Regenerate recorded episodes: check them against the dataset, or record them again
under another sensor.

Each episode's ``meta/guardian_episodes.jsonl`` line holds the env id and kwargs and the
reset seed; with the recorded applied action the env flies the same flight again
(envs are deterministic given seed and actions). :func:`replay_episode` does that and
reports how far the regenerated observations are from the stored ones — a check that a
dataset still matches the env code. :class:`ReplayPilot` (``pilot.name: replay``) flies
the same flights through the recorder, so a dataset can be re-recorded with other sensor
kwargs (a finer ray image) and the same labels.

Replay repeats a flight exactly only where its kernels do: on the machine (and library
versions) that recorded it. On another CPU the re-flown episode drifts from its recording
after a few hundred steps, as any chaotic flight does (README, "What repeats where"), and
:class:`ReplayPilot` refuses the flight once it departs; re-record on the recording machine.

    python -m guardian_policy.recording.replay datasets/canyon_expert_small --episode 0
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from guardian_policy.data import features as F
from guardian_policy.data.loading import open_dataset, read_columns, read_image_column
from guardian_policy.data.metadata import read_episode_meta
from guardian_policy.pilots.flight import Transition, fly
from guardian_policy.recording.config import EnvConfig
from guardian_policy.recording.recorder import make_env


def replay_episode(root: str | Path, episode: int) -> dict[str, float | int | bool]:
    """Re-fly ``episode`` of the dataset at ``root`` with its seed and applied actions.

    Returns:
        ``frames``; ``max_image_error`` (float copy, or the 8-bit image or video frame if
        there is none: up to 0.5/255, or the codec's error for video);
        ``max_state_error``; ``same_end`` (the regenerated flight ends at the same frame).
    """
    meta = {m["episode_index"]: m for m in read_episode_meta(root)}
    if episode not in meta:
        raise ValueError(
            f"episode must be an episode of {root} with metadata ({sorted(meta)[:10]}...). "
            f"Got {episode}."
        )
    m = meta[episode]
    ds = open_dataset(root, episodes=[episode])
    image_key = m["env"]["image_key"]
    obs_feature = F.float_copy_feature(ds.meta.features, image_key) or F.image_feature_key(image_key)
    applied_key = F.applied_action_feature(ds.meta.features)
    keys = [applied_key, "frame_index"]
    state_key = m["env"].get("state_key")
    if state_key is not None:
        keys.append(F.STATE)
    cols = read_columns(ds, keys)
    recorded = read_image_column(ds, obs_feature)
    recorded = recorded / np.float32(255.0) if recorded.dtype == np.uint8 else recorded

    actions = cols[applied_key]
    errors = {"image": 0.0, "state": 0.0}
    ends: list[int] = []

    def compare(t: Transition) -> None:
        errors["image"] = max(errors["image"], float(np.abs(t.observation[image_key] - recorded[t.step]).max()))
        if state_key is not None:
            state = np.abs(t.observation[state_key] - cols[F.STATE][t.step]).max()
            errors["state"] = max(errors["state"], float(state))
        if t.terminated or t.truncated:
            ends.append(t.step)

    env = make_env(EnvConfig(**m["env"]))
    try:
        fly(_Playback(actions), env, m["seed"], options=m.get("options"), max_steps=len(actions),
            on_step=compare)
    finally:
        env.close()
    img_err, state_err = errors["image"], errors["state"]
    ended_at = ends[0] if ends else None
    n = len(cols["frame_index"])
    last = n - 1
    same_end = ended_at == last or (ended_at is None and m.get("max_steps") == n)
    return {
        "frames": n,
        "max_image_error": img_err,
        "max_state_error": state_err,
        "same_end": bool(same_end),
    }


class _Playback:
    """Acts the recorded applied actions in order (:func:`replay_episode`'s pilot)."""

    def __init__(self, actions: np.ndarray) -> None:
        self.actions, self.k = actions, 0

    def reset(self, seed: int) -> None:
        self.k = 0

    def act(self, obs: Any, info: dict) -> np.ndarray:
        self.k += 1
        return self.actions[self.k - 1]


class ReplayPilot:
    """Flies a recorded dataset's episodes again, so they can be re-recorded under another
    sensor: ``guardian-policy record RECIPE --pilot.name=replay
    "--pilot.kwargs={root: SRC}" --augment.enabled=false "--env.kwargs={..., NEW SENSOR}"``
    with the source's seeds (``--seed``, ``--episodes``) and a new ``--dataset.root``.

    The env's dynamics do not read its sensor, so with the recorded seed and applied
    actions the flight is the same one; only the image changes. Each step's label
    (``action``), applied action, ``perturbed`` flag and gaze are the recorded ones, so a
    DAgger recording keeps its expert labels and its learner's actions. A recording with
    state kicks (``augment.mode: state``) cannot be replayed this way: the kicks are not
    actions, and the state check stops the first episode that has one.

    Args:
        env: the env (unused; the registry's factory signature).
        root: the source dataset (a local LeRobot dataset recorded by this package, with
            ``meta/guardian_episodes.jsonl``).
        state_key: observation key of the state vector checked against the recording;
            None skips the check.
        state_tol: largest allowed difference between the flown and the recorded state.

    Raises (from :meth:`reset` and :meth:`act`):
        ValueError: a seed the source has no episode for, or a flight that departs from
            the recording (the env code changed, or the new env kwargs change the
            dynamics): the recorder then drops the episode, the dataset keeps the ones
            before it.
    """

    def __init__(self, env: Any = None, *, root: str | Path, state_key: str | None = "state",
                 state_tol: float = 1e-4) -> None:
        del env
        self.root = str(root)
        meta = read_episode_meta(root)
        if not meta:
            raise ValueError(
                f"root must be a dataset recorded by guardian_policy (with {root}/meta/"
                "guardian_episodes.jsonl). Got one without it."
            )
        self._episode_of_seed = {int(m["seed"]): int(m["episode_index"]) for m in meta}
        ds = open_dataset(root)
        self._applied_key = F.applied_action_feature(ds.meta.features)
        keys = [F.ACTION, self._applied_key, "perturbed", F.GAZE, "episode_index"]
        self.state_key = state_key if F.STATE in ds.meta.features else None
        if self.state_key is not None:
            keys.append(F.STATE)
        self._cols = read_columns(ds, keys)
        self.state_tol = float(state_tol)
        self._rows = np.empty(0, dtype=np.intp)
        self._step = 0

    def reset(self, seed: int | None = None) -> None:
        """Start the source's episode of ``seed``."""
        if seed is None or int(seed) not in self._episode_of_seed:
            known = sorted(self._episode_of_seed)
            raise ValueError(
                f"seed must be a seed of an episode of {self.root} "
                f"({known[0]}..{known[-1]}, {len(known)} episodes). Got {seed!r}."
            )
        self._episode = self._episode_of_seed[int(seed)]
        self._rows = np.flatnonzero(self._cols["episode_index"] == self._episode)
        self._step = -1

    def act(self, observation: dict, info: dict) -> np.ndarray:
        """The recorded label of the next frame, after checking the flight still matches."""
        del info
        self._step += 1
        k = self._step
        if k >= len(self._rows):
            raise ValueError(
                f"episode {self._episode} of {self.root} ends after {len(self._rows)} frames, "
                "but the replayed flight goes on: it departs from the recording."
            )
        row = self._rows[k]
        if self.state_key is not None:
            err = float(np.abs(np.asarray(observation[self.state_key]) - self._cols[F.STATE][row]).max())
            if not err <= self.state_tol:
                raise ValueError(
                    f"episode {self._episode} of {self.root}, frame {k}: the state departs from "
                    f"the recording by {err:.3g} (> state_tol {self.state_tol:g}); the env code "
                    "or its dynamics kwargs differ from the recording's."
                )
        return self._cols[F.ACTION][row].copy()

    def replayed(self) -> tuple[np.ndarray, bool]:
        """The recorded applied action and ``perturbed`` flag of the frame :meth:`act` gave."""
        row = self._rows[self._step]
        return self._cols[self._applied_key][row].copy(), bool(np.asarray(self._cols["perturbed"][row]).any())

    def check_complete(self) -> None:
        """Raise ValueError unless the flight just ended on the recording's last frame."""
        if self._step != len(self._rows) - 1:
            raise ValueError(
                f"episode {self._episode} of {self.root} has {len(self._rows)} frames, but the "
                f"replayed flight ended after {self._step + 1}: it departs from the recording."
            )

    def gaze(self, t: float) -> tuple[float, float, float, bool] | None:
        """The recorded gaze of the current frame (``t`` is implied by the frame)."""
        x, y, valid = (float(v) for v in self._cols[F.GAZE][self._rows[self._step]])
        return (t, x, y, valid > 0.5)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("root")
    parser.add_argument("--episode", type=int, default=0)
    args = parser.parse_args(argv)
    out = replay_episode(args.root, args.episode)
    print(out)
    return out


if __name__ == "__main__":
    main()

"""A tiny image env and its pilot, for the data layer's tests and benchmark (no JSBSim).

``gymnasium.make(TOY_ID)`` (``"guardian_policy.recording.toy:guardian_policy/ToyImage-v0"``)
imports this module, which registers the id.

## Description

A point flies down a corridor at constant speed; the action steers its lateral offset
``y`` and its height ``z``. It crashes when ``|y| > 1`` or ``|z| > 1``.

## Action Space

``Box(-1, 1, (2,), float32)``: rates of ``y`` and ``z`` (units per second / 2).

## Observation Space

``Dict``: ``"camera"``: ``Box(0, 1, (3, rows, cols), float32)`` (smooth gradients that
move with the state, plus a pseudo-random texture so that quantization is visible);
``"state"``: ``Box(-inf, inf, (4,), float32)`` = ``(y, z, vy, vz)``.

## Episode End

Crash (``info["crash"]``, ``crash_cause = "wall"``) or ``max_steps`` steps (truncation).
A waypoint is "caught" every ``waypoint_every`` steps (``info["waypoints_caught"]``).

## Arguments

``rows=12, cols=16, max_steps=40, fps=20, step_sleep=0.0`` (seconds slept per step, to
make interruption tests deterministic), ``waypoint_every=10``.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from guardian_policy.pilots.base import GazeSample
from guardian_policy.recording.config import DatasetConfig, EnvConfig, PilotConfig, RecordConfig

_ID = "guardian_policy/ToyImage-v0"
TOY_ID = f"guardian_policy.recording.toy:{_ID}"
"""Id for ``gymnasium.make`` that imports this module first (so it registers)."""


class ToyImageEnv(gym.Env):
    """See the module docstring."""

    def __init__(
        self,
        rows: int = 12,
        cols: int = 16,
        max_steps: int = 40,
        fps: int = 20,
        step_sleep: float = 0.0,
        waypoint_every: int = 10,
    ) -> None:
        if max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer. Got {max_steps}.")
        self.rows, self.cols, self.max_steps = int(rows), int(cols), int(max_steps)
        self.dt, self.step_sleep, self.waypoint_every = 1.0 / fps, float(step_sleep), waypoint_every
        self.metadata = {"render_modes": [], "render_fps": int(fps)}
        self.observation_space = spaces.Dict(
            {
                "camera": spaces.Box(0.0, 1.0, (3, self.rows, self.cols), np.float32),
                "state": spaces.Box(-np.inf, np.inf, (4,), np.float32),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._yy, self._xx = np.meshgrid(
            np.linspace(0, 1, self.rows), np.linspace(0, 1, self.cols), indexing="ij"
        )
        self._p = np.zeros(4)
        self._t = 0

    def _obs(self) -> dict[str, np.ndarray]:
        y, z = self._p[:2]
        c0 = 0.5 + 0.4 * np.sin(
            3.0 * (self._xx - 0.3 * y) + 2.0 * (self._yy + 0.3 * z) + 0.05 * self._t
        )
        c1 = np.clip(
            1.0 - 4.0 * ((self._xx - 0.5 - 0.4 * y) ** 2 + (self._yy - 0.5 + 0.4 * z) ** 2), 0, 1
        )
        c2 = self._texture
        img = np.clip(np.stack([c0, c1, c2]), 0.0, 1.0).astype(np.float32)
        return {"camera": img, "state": self._p.astype(np.float32)}

    def _info(self, crash: bool = False) -> dict[str, Any]:
        return {
            "crash": crash,
            "crash_cause": "wall" if crash else "",
            "waypoints_caught": self._t // self.waypoint_every,
            "position": self._p[:2].copy(),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._p = np.concatenate([self.np_random.uniform(-0.3, 0.3, 2), np.zeros(2)])
        self._texture = self.np_random.random((self.rows, self.cols))
        self._t = 0
        return self._obs(), self._info()

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,) or not np.isfinite(a).all():
            raise ValueError(f"action must be a finite array of shape (2,). Got {action!r}.")
        if self.step_sleep:
            time.sleep(self.step_sleep)
        a = np.clip(a, -1.0, 1.0)
        self._p[2:] = 0.5 * a
        self._p[:2] += self._p[2:] * self.dt * 4.0
        self._t += 1
        crash = bool(np.abs(self._p[:2]).max() > 1.0)
        caught = self._t % self.waypoint_every == 0
        reward = (0.5 if caught else 0.0) + (0.0 if crash else 1e-4)
        truncated = (not crash) and self._t >= self.max_steps
        return self._obs(), reward, crash, truncated, self._info(crash)


class ToyPilot:
    """Steers the toy point back to the center line, with a little seeded noise and a
    simulated gaze on the point's image position."""

    def __init__(self, gain: float = 2.0, noise: float = 0.1) -> None:
        self.gain, self.noise = gain, noise
        self.rng = np.random.default_rng(0)
        self._last = (0.5, 0.5)

    def reset(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, observation: dict, info: dict) -> np.ndarray:
        y, z = observation["state"][:2]
        self._last = (float(np.clip(0.5 + 0.4 * y, 0, 1)), float(np.clip(0.5 - 0.4 * z, 0, 1)))
        a = -self.gain * np.array([y, z]) + self.noise * self.rng.standard_normal(2)
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def gaze(self, t: float) -> GazeSample:
        return GazeSample(t, self._last[0], self._last[1], True)


if _ID not in gym.registry:
    gym.register(id=_ID, entry_point=ToyImageEnv)


def toy_record_config(
    root: str, *, episodes: int = 3, max_steps: int = 20, seed: int = 0, **env_kwargs: Any
):
    """A :class:`~guardian_policy.recording.config.RecordConfig` that records the toy env with
    the toy pilot into ``root`` (tests, benchmark)."""
    return RecordConfig(
        env=EnvConfig(
            id=TOY_ID,
            kwargs={"max_steps": max_steps, **env_kwargs},
            image_key="camera",
            state_names=["y", "z", "vy", "vz"],
        ),
        pilot=PilotConfig(name="toy"),
        dataset=DatasetConfig(root=str(root), repo_id="local/toy", task="toy"),
        episodes=episodes,
        seed=seed,
        progress=False,
    )

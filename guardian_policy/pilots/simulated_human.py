"""A simulated human pilot: a competent task controller seen through human limitations.

The model (fixed before any experiment; the profiles live in ``profiles.yaml`` beside this
module, installed with the package, :data:`PROFILES_PATH`):

- **Intention.** A task controller says what a fully attentive pilot would command from
  what is on the display: the env's ``human_intent`` where its EnvSpec names one
  (ForestTarget's ``ForestTeleoperator``: a person's speed choice and discrete corrections),
  else its scripted expert (:func:`~guardian_policy.pilots.make_intent`).
- **Perception-action delay.** The intention reaches the stick after the reaction delay
  ``tau`` (100-400 ms in tracking tasks, McRuer & Jex 1967's crossover model), of which a
  skilled pilot hides the fraction ``anticipation`` by prediction (Wickens & Hollands,
  "Engineering Psychology and Human Performance"): effective delay
  ``tau_eff = reaction_delay_s * (1 - anticipation)``. The delay is fractional (linear
  interpolation between control steps), so it is not rounded to the control period.
- **Gain.** The command is the delayed intention times ``gain`` (under-steering below 1).
- **Motor noise.** An Ornstein-Uhlenbeck process (stationary std ``motor_noise``,
  correlation time ``motor_noise_tau_s``) is added: the remnant of human-operator models.
- **Cognitive overload.** Distraction episodes arrive as a Poisson process with rate
  ``distraction_rate_per_min`` during attentive flight and last a lognormal time with mean
  ``distraction_s`` (sigma 0.5): glances of 1-2 s away from the road are what in-vehicle
  studies measure, and those over 2 s raise crash risk (Klauer et al. 2006). While
  distracted the eye rests on the instrument panel (off the forward view) and the stick
  is held at its last command while the motor noise keeps drifting it. After each
  episode a re-orientation delay ``reorientation_s`` passes before tracking resumes.
  Crashes are never scripted: they follow from a held stick in a curving canyon
  or among trees.
- **Gaze.** :class:`~guardian_policy.pilots.gaze_model.GazeModel`.

Expected share of time distracted: ``d / (d + 60 / rate)`` with ``d = distraction_s``.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from guardian_policy.pilots.base import GazeSample, Pilot
from guardian_policy.pilots.gaze_model import GazeModel

#: the shipped profiles; package data, so an installed wheel has them too
PROFILES_PATH = Path(__file__).resolve().parent / "profiles.yaml"


@dataclass(frozen=True)
class HumanProfile:
    """Parameters of one simulated pilot (units: seconds, stick units in [-1, 1], degrees)."""

    name: str
    description: str = ""
    # --- perception-action ---
    reaction_delay_s: float = 0.25
    anticipation: float = 0.3
    gain: float = 0.9
    motor_noise: float = 0.08
    motor_noise_tau_s: float = 0.5
    # --- gaze ---
    gaze_rate_hz: float = 60.0
    fixation_s: float = 0.3
    fixation_noise_deg: float = 1.0
    blink_rate_per_min: float = 12.0
    blink_s: float = 0.15
    target_weights: dict[str, float] = field(
        default_factory=lambda: {"waypoint": 0.5, "threat": 0.3, "path": 0.2}
    )
    # --- cognitive overload ---
    distraction_rate_per_min: float = 2.0
    distraction_s: float = 1.5
    reorientation_s: float = 0.4

    def __post_init__(self) -> None:
        checks = {
            "reaction_delay_s": (0.0, 2.0), "anticipation": (0.0, 0.95), "gain": (0.0, 2.0),
            "motor_noise": (0.0, 1.0), "motor_noise_tau_s": (1e-3, 10.0),
            "gaze_rate_hz": (1.0, 2000.0), "fixation_s": (0.02, 5.0),
            "fixation_noise_deg": (0.0, 20.0), "blink_rate_per_min": (0.0, 120.0),
            "blink_s": (0.0, 2.0), "distraction_rate_per_min": (0.0, 120.0),
            "distraction_s": (0.0, 60.0), "reorientation_s": (0.0, 10.0),
        }
        for name, (lo, hi) in checks.items():
            v = getattr(self, name)
            if not (isinstance(v, int | float) and lo <= v <= hi):
                raise ValueError(f"profile {self.name!r}: {name} must be in [{lo}, {hi}]. Got {v!r}.")

    @property
    def effective_delay_s(self) -> float:
        """Delay from intention to stick after anticipation."""
        return self.reaction_delay_s * (1.0 - self.anticipation)

    @property
    def expected_distraction_fraction(self) -> float:
        """Long-run share of time spent distracted."""
        if self.distraction_rate_per_min == 0:
            return 0.0
        d = self.distraction_s
        return d / (d + 60.0 / self.distraction_rate_per_min)


def load_profiles(path: str | Path | None = None) -> dict[str, HumanProfile]:
    """The named profiles of a profiles file, in file order.

    Args:
        path: a YAML file with a ``profiles`` mapping of name -> :class:`HumanProfile`
            fields (the shape of the shipped file); None: the shipped profiles,
            :data:`PROFILES_PATH`.

    Raises:
        TypeError: ``path`` is not a string, a path or None.
        FileNotFoundError: ``path`` (or, for None, the shipped file) does not exist.
        ValueError: the file has no ``profiles`` mapping, or a profile has unknown fields.
    """
    if path is None:
        path = PROFILES_PATH
        if not path.is_file():
            raise FileNotFoundError(
                f"the shipped pilot profiles file {path} does not exist: the package was "
                "installed without its package data (pyproject.toml's package-data)."
            )
    elif isinstance(path, str | Path):
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"path: pilot profiles file {path} does not exist.")
    else:
        raise TypeError(f"path must be a str, a Path or None. Got {type(path).__name__}.")
    data = yaml.safe_load(path.read_text()) or {}
    entries = data.get("profiles")
    if not isinstance(entries, dict) or not entries:
        raise ValueError(f"{path} must have a non-empty 'profiles' mapping of name -> parameters.")
    known = {f.name for f in dataclasses.fields(HumanProfile)}
    profiles = {}
    for name, params in entries.items():
        unknown = sorted(set(params) - known)
        if unknown:
            raise ValueError(f"{path}: profile {name!r} has unknown fields {unknown}.")
        profiles[name] = HumanProfile(name=name, **params)
    return profiles


class SimulatedHumanPilot(Pilot):
    """A human-like pilot around a task ``controller`` (see the module docstring).

    Args:
        controller: a pilot with ``reset(seed)`` and ``act(observation, info)``, usually the
            environment's expert; its command is the simulated pilot's intention.
        profile: a :class:`HumanProfile` or a profile name of ``profiles_file``.
        dt: control period of the environment (s).
        fov_deg: field of view (horizontal, vertical) of the observation, for gaze noise.
        profiles_file: the profiles file a name is looked up in (see :func:`load_profiles`);
            None: the shipped profiles, :data:`PROFILES_PATH`.
    """

    def __init__(
        self,
        controller: Pilot,
        profile: HumanProfile | str,
        *,
        dt: float = 0.05,
        fov_deg: tuple[float, float] = (120.0, 60.0),
        profiles_file: str | Path | None = None,
    ) -> None:
        if isinstance(profile, str):
            profiles = load_profiles(profiles_file)
            if profile not in profiles:
                raise ValueError(
                    f"profile must be one of {list(profiles)} (from {profiles_file or PROFILES_PATH}). "
                    f"Got {profile!r}."
                )
            profile = profiles[profile]
        if not isinstance(profile, HumanProfile):
            raise TypeError(f"profile must be a HumanProfile or a name. Got {type(profile).__name__}.")
        if not dt > 0:
            raise ValueError(f"dt must be positive seconds. Got {dt}.")
        self.controller = controller
        self.profile = profile
        self.dt = float(dt)
        self.fov_deg = tuple(float(f) for f in fov_deg)
        self.reset(None)

    # --- episode ---

    def reset(self, seed: int | None = None) -> None:
        p = self.profile
        self.rng = np.random.default_rng(seed)
        self.controller.reset(None if seed is None else seed + 7)
        self.t = 0.0
        n_hist = int(math.ceil(p.effective_delay_s / self.dt)) + 2
        self._intentions: deque[tuple[float, np.ndarray]] = deque(maxlen=n_hist)
        self._ou: np.ndarray | None = None
        self._command: np.ndarray | None = None
        self._held: np.ndarray | None = None
        self._distraction_end = -math.inf
        self._reorient_end = -math.inf
        self._next_distraction = self._draw_arrival(0.0)
        self.eye = GazeModel(
            self.rng,
            rate_hz=p.gaze_rate_hz,
            fixation_s=p.fixation_s,
            fixation_noise_deg=p.fixation_noise_deg,
            blink_rate_per_min=p.blink_rate_per_min,
            blink_s=p.blink_s,
            target_weights=p.target_weights,
            fov_deg=self.fov_deg,
        )

    def _draw_arrival(self, t: float) -> float:
        rate = self.profile.distraction_rate_per_min / 60.0
        return t + (self.rng.exponential(1.0 / rate) if rate > 0 else math.inf)

    def _draw_duration(self) -> float:
        mean, sigma = self.profile.distraction_s, 0.5
        return float(self.rng.lognormal(math.log(max(mean, 1e-6)) - sigma**2 / 2, sigma)) if mean > 0 else 0.0

    # --- state ---

    @property
    def distracted(self) -> bool:
        """True while the pilot's attention is off the task (at the current time)."""
        return self.t < self._distraction_end

    @property
    def reorienting(self) -> bool:
        return self._distraction_end <= self.t < self._reorient_end

    def _update_attention(self) -> None:
        if not self.distracted and not self.reorienting and self.t >= self._next_distraction:
            self._distraction_end = self.t + self._draw_duration()
            self._reorient_end = self._distraction_end + self.profile.reorientation_s
            self._next_distraction = self._draw_arrival(self._distraction_end)
            self._held = None if self._command is None else self._command.copy()

    def _delayed_intention(self) -> np.ndarray:
        target = self.t - self.profile.effective_delay_s
        hist = self._intentions
        if target <= hist[0][0]:
            return hist[0][1]
        for (t0, u0), (t1, u1) in zip(list(hist)[:-1], list(hist)[1:], strict=True):
            if t0 <= target <= t1:
                w = (target - t0) / max(t1 - t0, 1e-12)
                return (1 - w) * u0 + w * u1
        return hist[-1][1]

    # --- pilot interface ---

    def act(self, observation: Any, info: dict) -> np.ndarray:
        p = self.profile
        intention = np.asarray(self.controller.act(observation, info), dtype=np.float64)
        self._intentions.append((self.t, intention))
        self._update_attention()
        if self._ou is None:
            self._ou = np.zeros_like(intention)
        # Ornstein-Uhlenbeck step with stationary std motor_noise
        a = math.exp(-self.dt / p.motor_noise_tau_s)
        self._ou = a * self._ou + p.motor_noise * math.sqrt(1 - a * a) * self.rng.normal(size=intention.shape)
        if (self.distracted or self.reorienting) and self._held is not None:
            base = self._held
        else:
            base = p.gain * self._delayed_intention()
        command = np.minimum(np.maximum(base + self._ou, -1.0), 1.0)  # np.clip, cheaper per call
        if not (self.distracted or self.reorienting):
            self._command = np.minimum(np.maximum(base, -1.0), 1.0)
        targets = info.get("gaze_targets", {}) if isinstance(info, dict) else {}
        self.eye.advance(self.t, self.t + self.dt, targets, self.distracted)
        self.t += self.dt
        return command.astype(np.float32)

    def gaze(self, t: float) -> GazeSample:
        return self.eye.sample(t)

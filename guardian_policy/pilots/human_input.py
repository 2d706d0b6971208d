"""A person at the stick: keyboard or joystick through pygame.

The keyboard gives a digital input; a stick is continuous. Keys are therefore turned into
stick positions by a first-order ramp (``rate`` stick units per second towards the
pressed direction, back to centre when released), which is how keyboard flight
simulators make arrows fly smoothly.

=============  ===========  ==========================================
input          keyboard     joystick
=============  ===========  ==========================================
roll           left/right   axis ``roll_axis`` (default 0)
pitch          up/down      axis ``pitch_axis`` (default 1), pull = back
=============  ===========  ==========================================

Pitch follows the flight-simulator convention: the down arrow (stick back) pulls.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from guardian_policy.pilots.base import GazeSample, Pilot


class KeyboardPilot(Pilot):
    """Arrow keys -> (roll, pitch) in [-1, 1].

    Args:
        pressed: returns the set of pressed key names among ``{"left", "right", "up",
            "down"}`` (the play loop reads them from pygame; tests script them).
        dt: control period (s).
        rate: stick units per second of the ramp.
        gaze: optional gaze source with ``gaze(t)`` (mouse, eye tracker).
    """

    def __init__(self, pressed: Callable[[], set[str]], dt: float = 0.05, rate: float = 4.0,
                 gaze: Any = None) -> None:
        if not dt > 0 or not rate > 0:
            raise ValueError(f"dt and rate must be positive. Got dt={dt}, rate={rate}.")
        self.pressed, self.dt, self.rate, self.gaze_source = pressed, float(dt), float(rate), gaze
        self.stick = np.zeros(2, dtype=np.float32)

    def reset(self, seed: int | None = None) -> None:
        self.stick[:] = 0.0

    def act(self, observation: Any, info: dict) -> np.ndarray:
        keys = self.pressed()
        target = np.array([("right" in keys) - ("left" in keys), ("down" in keys) - ("up" in keys)],
                          dtype=np.float32)
        step = self.rate * self.dt
        self.stick += np.clip(target - self.stick, -step, step)
        return self.stick.copy()

    def gaze(self, t: float) -> GazeSample:
        return self.gaze_source.gaze(t) if self.gaze_source is not None else super().gaze(t)


class JoystickPilot(Pilot):
    """Joystick axes -> (roll, pitch), with a dead zone.

    Args:
        axes: returns the joystick's axis values (``[joystick.get_axis(i) ...]``).
        roll_axis, pitch_axis: which axes.
        invert_pitch: the stick pulled back reads positive on most joysticks (pull = +1).
        dead_zone: |value| below this reads 0.
        gaze: optional gaze source.
    """

    def __init__(self, axes: Callable[[], Sequence[float]], roll_axis: int = 0, pitch_axis: int = 1,
                 invert_pitch: bool = False, dead_zone: float = 0.05, gaze: Any = None) -> None:
        self.axes, self.roll_axis, self.pitch_axis = axes, roll_axis, pitch_axis
        self.sign = -1.0 if invert_pitch else 1.0
        self.dead_zone, self.gaze_source = float(dead_zone), gaze

    def act(self, observation: Any, info: dict) -> np.ndarray:
        values = self.axes()
        u = np.array([values[self.roll_axis], self.sign * values[self.pitch_axis]], dtype=np.float32)
        u[np.abs(u) < self.dead_zone] = 0.0
        return np.clip(u, -1.0, 1.0)

    def gaze(self, t: float) -> GazeSample:
        return self.gaze_source.gaze(t) if self.gaze_source is not None else super().gaze(t)

"""A simulated eye: fixations on what matters for the task, saccades, blinks, glances away.

Parameters come from the eye-movement literature, not from our experiments:

- fixation durations are gamma distributed with a mean of 200-400 ms in visual tasks
  (Rayner 1998, "Eye movements in reading and information processing");
- saccade duration follows the main sequence, about ``21 ms + 2.2 ms/deg * amplitude``
  (Carpenter 1988; Baloh et al. 1975);
- fixation noise (tracker plus fixational eye movements) is about 1 degree of visual angle,
  the accuracy of common video eye trackers;
- blinks arrive at about 10-20 per minute and last 100-400 ms (Stern et al. 1984);
  trackers report them as invalid samples;
- trackers sample at 60-120 Hz.

Targets are read from ``info["gaze_targets"]``, a dict of normalized image points (see
:data:`~guardian_policy.pilots.base.GAZE_TARGETS`). While the pilot is distracted the
eye rests on an off-view region (the instrument panel), whose samples fall outside the
observation and are therefore invalid.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from guardian_policy.pilots.base import GazeSample, sanitize_gaze


def _finite(point) -> bool:
    """``np.all(np.isfinite(point))`` for a gaze target ``(2,)``: plain floats, as it runs
    several times a control step."""
    return all(math.isfinite(v) for v in point)


class GazeModel:
    """Fixation-saccade process sampled at ``rate_hz``.

    Args:
        rng: the pilot's generator.
        rate_hz: tracker sampling rate.
        fixation_s: mean fixation duration (gamma, shape 4).
        fixation_noise_deg: standard deviation of the gaze error on a fixation (degrees).
        blink_rate_per_min, blink_s: blink arrivals (Poisson) and duration.
        target_weights: relative probability of fixating each named target.
        fov_deg: (horizontal, vertical) field of view of the observation, to turn degrees
            into normalized image units.
        panel_xy: where the eye rests when distracted (outside [0, 1]^2 = off the view).
    """

    def __init__(
        self,
        rng: np.random.Generator,
        *,
        rate_hz: float,
        fixation_s: float,
        fixation_noise_deg: float,
        blink_rate_per_min: float,
        blink_s: float,
        target_weights: dict[str, float],
        fov_deg: tuple[float, float],
        panel_xy: tuple[float, float] = (0.5, 1.3),
    ) -> None:
        self.rng = rng
        self.period = 1.0 / rate_hz
        self.fixation_s = fixation_s
        self.noise = np.array([fixation_noise_deg / fov_deg[0], fixation_noise_deg / fov_deg[1]])
        self.deg_per_unit = np.array(fov_deg, dtype=float)
        self.blink_rate = blink_rate_per_min / 60.0
        self.blink_s = blink_s
        self.weights = dict(target_weights)
        self.panel = np.array(panel_xy, dtype=float)
        self.samples: deque[GazeSample] = deque(maxlen=int(4 * rate_hz))
        self.t_next = 0.0
        self.pos = np.array([0.5, 0.5])
        self.target = "path"
        self.offset = np.zeros(2)
        self.fixation_end = 0.0
        self.saccade: tuple[float, float, np.ndarray, np.ndarray] | None = None
        self.next_blink = self._draw_blink(0.0)
        self.blink_end = -1.0
        self.distracted = False

    def _draw_blink(self, t: float) -> float:
        return t + (self.rng.exponential(1.0 / self.blink_rate) if self.blink_rate > 0 else math.inf)

    def _start_saccade(self, t: float, goal: np.ndarray) -> None:
        amplitude = float(np.linalg.norm((goal - self.pos) * self.deg_per_unit))
        duration = 0.021 + 0.0022 * amplitude
        self.saccade = (t, t + duration, self.pos.copy(), goal.copy())

    def _choose_target(self, targets: dict[str, np.ndarray]) -> str | None:
        names = [n for n, w in self.weights.items() if w > 0 and n in targets
                 and _finite(targets[n])]
        if not names:
            return None
        w = np.array([self.weights[n] for n in names], dtype=float)
        return names[int(self.rng.choice(len(names), p=w / w.sum()))]

    def advance(self, t0: float, t1: float, targets: dict[str, np.ndarray], distracted: bool) -> None:
        """Generate the samples of ``[t0, t1)`` given this step's targets and attention."""
        while self.t_next < t1:
            t = max(self.t_next, t0)
            self._tick(t, targets, distracted)
            self.t_next += self.period

    def _tick(self, t: float, targets: dict[str, np.ndarray], distracted: bool) -> None:
        if distracted != self.distracted:
            self.distracted = distracted
            self.fixation_end = t  # a glance away, or back, starts now
        if t >= self.fixation_end and (self.saccade is None or t >= self.saccade[1]):
            if distracted:
                goal, self.target = self.panel, "panel"
                self.fixation_end = math.inf
            else:
                name = self._choose_target(targets)
                self.target = name or "path"
                goal = targets[name] if name else np.array([0.5, 0.5])
                self.fixation_end = t + self.rng.gamma(4.0, self.fixation_s / 4.0)
            self.offset = self.rng.normal(0.0, 1.0, 2) * self.noise
            self._start_saccade(t, np.asarray(goal, dtype=float))
        if self.saccade is not None and t < self.saccade[1]:
            start, end, p0, p1 = self.saccade
            frac = (t - start) / max(end - start, 1e-9)
            self.pos = p0 + frac * (p1 - p0)
        elif self.target in targets and _finite(targets[self.target]):
            # smooth pursuit: the eye follows the fixated object as it moves in the view
            self.pos = np.asarray(targets[self.target], dtype=float) + self.offset
        elif self.target == "panel":
            self.pos = self.panel + self.offset
        if t >= self.next_blink:
            self.blink_end = t + self.blink_s
            self.next_blink = self._draw_blink(self.blink_end)
        blinking = t < self.blink_end
        jitter = self.rng.normal(0.0, 0.2, 2) * self.noise
        x, y = self.pos + jitter
        self.samples.append(sanitize_gaze(t, x, y, valid=not blinking))

    def sample(self, t: float) -> GazeSample:
        """The latest sample at or before ``t`` (invalid if none yet)."""
        for s in reversed(self.samples):
            if s.t <= t + 1e-9:
                return s
        return GazeSample(float(t), math.nan, math.nan, False)

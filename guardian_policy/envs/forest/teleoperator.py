"""How a person flies ForestTarget's drone to the chair: the intention that a simulated
pilot's human limitations act on (:class:`~guardian_policy.pilots.SimulatedHumanPilot`).

:class:`~guardian_policy.envs.forest.expert.ForestExpert` is an autopilot. It holds 2 m/s in
the open and revises its command at every control step. A person on the sticks does
neither. The model below was fixed before any experiment flew with it, and is never tuned on
the experiment's results:

- **Speed choice.** Each flight the person picks a cruise speed: lognormal, median
  ``speed_median`` = 1.5 m/s, log-spread ``speed_sigma`` = 0.33 (mean 1.58 m/s, standard
  deviation 0.54 m/s), clipped to ``speed_range``. This is the one measurement of people
  flying this task: the six people of the paper's field test reached a red chair with
  max(v) = 1.56 ± 0.52 m/s when flying alone (Yin et al., "Towards Cooperative Flight Control
  Using Visual-Attention", field-test table). The pilots-alone condition is therefore
  calibrated on people. What the guardian changes is still a prediction.
- **Steering law.** People slow down through narrow passages. The speed a person sustains
  along a path of width ``W`` is proportional to ``W`` (Accot & Zhai 1997, "Beyond Fitts'
  law: models for trajectory-based HCI tasks", CHI '97). The cruise speed holds while the
  nearest trunk is at least ``comfort_clearance`` (2 m) from the drone's rotors. Closer,
  it scales by ``clearance / comfort_clearance``, to no less than ``min_speed_ratio`` of
  the cruise speed.
- **Intermittent correction.** People correct in discrete moves. Each move is planned from
  what they see, then runs open loop for a refractory interval of about 0.2-0.5 s (Craik
  1947, "Theory of the human operator in control systems", Br. J. Psychol. 38; Loram,
  Gollee, Lakie & Gawthrop 2011, "Human control of an inverted pendulum: is continuous
  control necessary?", J. Physiol. 589). The plan (heading, speed, height, yaw) is revised
  at intervals drawn uniformly from ``correction_interval_s``, and the command is held in
  between. The pilot's reaction delay acts on top of this (SimulatedHumanPilot), so a held
  move runs past what it aimed at: overshoot, then a correction.

The route is the expert's own planner: the least turn from the chair's bearing that leaves
a free path (the person sees the trees, as the expert does). The profile of the person
(delay, gain, motor noise, distraction, gaze) is applied by SimulatedHumanPilot, as on
every env.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from guardian_policy.envs.forest.expert import ForestExpert


class ForestTeleoperator:
    """A person's intended command on ForestTarget (see the module docstring).

    Args:
        speed_median: median cruise speed over flights (m/s).
        speed_sigma: standard deviation of the log cruise speed over flights.
        speed_range: (lowest, highest) cruise speed drawn (m/s).
        comfort_clearance: clearance (m) from the nearest trunk below which the person
            slows in proportion to it.
        min_speed_ratio: the steering law's slowest speed, as a share of the cruise speed.
        correction_interval_s: (shortest, longest) time (s) a planned move runs before the
            next revision; each interval is drawn uniformly.
        dt: the env's control period (s): each ``act`` advances the person's clock by it.
        expert_kwargs: for the route planner
            (:class:`~guardian_policy.envs.forest.expert.ForestExpert`; its ``cruise_speed``
            is set at each revision).

    Raises:
        ValueError: a bad argument; the message names it and the value.
    """

    def __init__(self, *, speed_median: float = 1.5, speed_sigma: float = 0.33,
                 speed_range: tuple[float, float] = (0.6, 3.0), comfort_clearance: float = 2.0,
                 min_speed_ratio: float = 0.3,
                 correction_interval_s: tuple[float, float] = (0.2, 0.5), dt: float = 0.1,
                 **expert_kwargs: Any) -> None:
        for name, v in (("speed_median", speed_median), ("comfort_clearance", comfort_clearance),
                        ("dt", dt)):
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number. Got {v!r}.")
        if not (isinstance(speed_sigma, int | float) and 0 <= speed_sigma <= 2):
            raise ValueError(f"speed_sigma must be in [0, 2]. Got {speed_sigma!r}.")
        if not (isinstance(min_speed_ratio, int | float) and 0 < min_speed_ratio <= 1):
            raise ValueError(f"min_speed_ratio must be in (0, 1]. Got {min_speed_ratio!r}.")
        for name, pair in (("speed_range", speed_range), ("correction_interval_s", correction_interval_s)):
            ok = (len(pair) == 2 and all(isinstance(v, int | float) for v in pair)
                  and 0 < pair[0] <= pair[1] and math.isfinite(pair[1]))
            if not ok:
                raise ValueError(f"{name} must be (low, high) with 0 < low <= high. Got {pair!r}.")
        self.speed_median, self.speed_sigma = float(speed_median), float(speed_sigma)
        self.speed_range = (float(speed_range[0]), float(speed_range[1]))
        self.comfort_clearance, self.min_speed_ratio = float(comfort_clearance), float(min_speed_ratio)
        self.correction_interval_s = (float(correction_interval_s[0]), float(correction_interval_s[1]))
        self.planner = ForestExpert(**expert_kwargs)
        self.dt = float(dt)
        self.reset(None)

    @classmethod
    def for_env(cls, env: Any, **kwargs: Any) -> ForestTeleoperator:
        """The teleoperator with ``env``'s action scaling and control period; ``kwargs`` as
        for the constructor."""
        core = getattr(env, "unwrapped", env)
        scale = np.asarray(core.action_scale, dtype=np.float64)
        kwargs.setdefault("max_speed", tuple(float(v) for v in scale[:3]))
        kwargs.setdefault("max_yaw_rate_deg", math.degrees(float(scale[3])))
        kwargs.setdefault("dt", float(core.dt))
        return cls(**kwargs)

    def reset(self, seed: int | None = None) -> None:
        """Start a flight: draw its cruise speed (from ``seed``) and forget the last move."""
        self.rng = np.random.default_rng(seed)
        lo, hi = self.speed_range
        drawn = self.speed_median * math.exp(self.speed_sigma * self.rng.standard_normal())
        self.cruise_speed = float(min(max(drawn, lo), hi))
        self.planner.reset(seed)
        self.t = 0.0
        self._next_revision = 0.0
        self._command: np.ndarray | None = None

    def clearance(self, info: dict[str, Any]) -> float:
        """Distance (m) from the drone's rotors to the nearest trunk of ``info["obstacles"]``
        (inf: none listed)."""
        rows = np.asarray(info["obstacles"])[: int(info["obstacles_num"])]
        if len(rows) == 0:
            return math.inf
        p = np.asarray(info["position"], dtype=np.float64)[:2]
        gaps = np.hypot(rows[:, 0] - p[0], rows[:, 1] - p[1]) - rows[:, 3] - float(info["drone_radius"])
        return float(max(gaps.min(), 0.0))

    def speed_for(self, clearance: float) -> float:
        """The steering law: the speed (m/s) the person flies at ``clearance`` (m)."""
        ratio = min(1.0, max(clearance / self.comfort_clearance, self.min_speed_ratio))
        return self.cruise_speed * ratio

    def act(self, obs: Any, info: dict[str, Any]) -> np.ndarray:
        """The intended command ``(4,)`` float32 in [-1, 1]: revised when a move has run its
        interval, held otherwise."""
        if self._command is None or self.t >= self._next_revision - 1e-9:
            self.planner.cruise_speed = self.speed_for(self.clearance(info))
            self._command = self.planner.act(obs, info)
            lo, hi = self.correction_interval_s
            self._next_revision = self.t + float(self.rng.uniform(lo, hi))
        self.t += self.dt
        return self._command.copy()

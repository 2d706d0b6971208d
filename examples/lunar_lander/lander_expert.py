"""PadExpert: a pad-aware scripted lander pilot with privileged information (the pad, the ground).

A PD controller in the state's units (see :class:`lunar_lander_pad.LunarLanderPadEnv`),
of the form of gymnasium's ``heuristic`` but measured to the pad instead of the viewport's
centre, with a height target that first clears the ground between the lander and the pad:

- attitude: the target angle leans the thrust towards the pad,
  ``angle* = clip(k_x dx + k_v vx, -max_angle, max_angle)``; the side engines act on
  ``k_a (angle* - angle) - k_w angular_velocity``;
- height: the target height falls with the remaining offset, ``y* = max(k_h |dx|,
  clearance)``, ``clearance`` the highest ground between lander and pad plus a margin; the
  main engine acts on ``k_y (y* - y) - k_vy vy``;
- on the ground (a leg touching): no side engines, the main engine only brakes the fall,
  so the lander comes to rest and Box2D puts it to sleep (the success condition).

The gains are gymnasium's heuristic's except ``k_h``: 1.5 instead of 0.55 keeps the lander
higher until it is over the pad (with 0.55 it touched down at the pad's edge and slid off
the slope beside it). Tuned on seeds 10000..10199 only (the env's reserved tuning seeds):
0.55 landed 75 of 100, 1.0 99, 1.5 100 and 100 of the next 100.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.envs.box2d.lunar_lander import LEG_DOWN, SCALE, VIEWPORT_H, VIEWPORT_W

HALF_W = VIEWPORT_W / SCALE / 2  # state x unit (m)
HALF_H = VIEWPORT_H / SCALE / 2  # state y unit (m)


class PadExpert:
    """Lands on the pad whose position ``info`` gives (privileged: ``pad_x``, ``pad_y``,
    ``terrain``, ``position``).

    Keyword Args:
        k_x, k_v: target angle per offset and per horizontal speed (state units).
        max_angle: the largest target lean (rad).
        k_h: target height per offset (state units).
        clearance: margin over the highest ground between lander and pad (m).
        k_a, k_w: attitude loop gains (angle error, angular velocity).
        k_y, k_vy: height loop gains (height error, vertical speed).
        gain: output gain (gymnasium's heuristic uses 20).

    Raises:
        ValueError: a gain that is negative or not finite (the message names it).

    Examples:
        >>> expert = PadExpert()
        >>> expert.reset(0)
        >>> action = expert.act(observation, info)  # float32 (2,): (main, lateral) in [-1, 1]
    """

    def __init__(self, *, k_x: float = 0.5, k_v: float = 1.0, max_angle: float = 0.4, k_h: float = 1.5,
                 clearance: float = 1.5, k_a: float = 0.5, k_w: float = 1.0, k_y: float = 0.5,
                 k_vy: float = 0.5, gain: float = 20.0) -> None:
        params = {"k_x": k_x, "k_v": k_v, "max_angle": max_angle, "k_h": k_h, "clearance": clearance,
                  "k_a": k_a, "k_w": k_w, "k_y": k_y, "k_vy": k_vy, "gain": gain}
        for name, value in params.items():
            if not (isinstance(value, int | float) and np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite non-negative number. Got {value!r}.")
        for name, value in params.items():
            setattr(self, name, float(value))

    @classmethod
    def for_env(cls, env: Any, **kwargs: Any) -> PadExpert:
        """The expert of ``env`` (``guardian_policy.pilots.make_expert`` builds it so)."""
        return cls(**kwargs)

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset: the expert is deterministic and stateless."""

    def act(self, observation: Any, info: dict) -> np.ndarray:
        """(main, lateral) float32 (2,) in [-1, 1] from ``observation["state"]`` (8,) and
        the privileged ``info``."""
        if not (isinstance(observation, dict) and "state" in observation):
            raise TypeError(f"observation must be LunarLanderPad's dict with a 'state' entry. "
                            f"Got {type(observation).__name__}.")
        for key in ("pad_x", "terrain", "position"):
            if key not in info:
                raise ValueError(f"info must hold LunarLanderPad's privileged {key!r}. Got keys {sorted(info)}.")
        s = np.asarray(observation["state"], dtype=np.float64)
        _, y, vx, vy, angle, omega, left, right = s
        x_m = float(info["position"][0])
        dx = (x_m - float(info["pad_x"])) / HALF_W
        target_angle = float(np.clip(self.k_x * dx + self.k_v * vx, -self.max_angle, self.max_angle))
        target_y = max(self.k_h * abs(dx), self._clearance(info, x_m))
        angle_todo = (target_angle - angle) * self.k_a - omega * self.k_w
        hover_todo = (target_y - y) * self.k_y - vy * self.k_vy
        if left or right:  # on the ground: stop, and let it come to rest
            angle_todo = 0.0
            hover_todo = -vy * self.k_vy
        return np.clip([hover_todo * self.gain - 1.0, -angle_todo * self.gain], -1.0, 1.0).astype(np.float32)

    def _clearance(self, info: dict, x_m: float) -> float:
        """The state y that clears the ground between the lander and the pad by ``clearance``."""
        terrain = np.asarray(info["terrain"], dtype=np.float64)
        pad_x, pad_y = float(info["pad_x"]), float(info.get("pad_y", terrain[:, 1].min()))
        lo, hi = min(x_m, pad_x), max(x_m, pad_x)
        # ground points strictly between, plus the ground under the lander itself
        between = terrain[(terrain[:, 0] > lo) & (terrain[:, 0] < hi), 1]
        here = np.interp(x_m, terrain[:, 0], terrain[:, 1])
        top = max(float(between.max()) if between.size else pad_y, float(here))
        if top <= pad_y:
            return 0.0
        return (top + self.clearance - (pad_y + LEG_DOWN / SCALE)) / HALF_H


"""The classic synthetic pilots of the shared-autonomy literature.

Reddy, Dragan & Levine (2018), "Shared Autonomy via Deep Reinforcement Learning", and
Schaff & Walter (2020), "Residual Policy Learning for Shared Autonomy", evaluate assistants
with degraded versions of a competent pilot: noisy (random actions with probability eps),
laggy (repeats its previous action with probability 0.8), noop (does nothing) and
sensor-limited (blind to part of the state). Each wraps a base pilot, usually the
environment's scripted expert, and keeps its gaze.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from guardian_policy.pilots.base import GazeSample, Pilot


class _Wrapped(Pilot):
    def __init__(self, base: Pilot) -> None:
        if not hasattr(base, "act"):
            raise TypeError(f"base must be a pilot with act(observation, info). Got {type(base).__name__}.")
        self.base = base
        self.rng = np.random.default_rng()
        # a user's expert may be any object with act and reset (make_pilot accepts it): one
        # without gaze models no eyes
        self._base_gaze = getattr(base, "gaze", None)

    def reset(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)
        self.base.reset(None if seed is None else seed + 1)

    def gaze(self, t: float) -> GazeSample:
        if self._base_gaze is None:
            return GazeSample(float(t), math.nan, math.nan, False)
        return self._base_gaze(t)


class NoisyPilot(_Wrapped):
    """With probability ``eps`` a uniformly random action replaces the base pilot's."""

    def __init__(self, base: Pilot, eps: float = 0.3, low: float = -1.0, high: float = 1.0) -> None:
        super().__init__(base)
        if not 0.0 <= eps <= 1.0:
            raise ValueError(f"eps must be in [0, 1]. Got {eps}.")
        self.eps, self.low, self.high = float(eps), float(low), float(high)

    def act(self, observation: Any, info: dict) -> np.ndarray:
        action = np.asarray(self.base.act(observation, info), dtype=np.float32)
        if self.rng.random() < self.eps:
            return self.rng.uniform(self.low, self.high, action.shape).astype(np.float32)
        return action


class LaggyPilot(_Wrapped):
    """With probability ``p_repeat`` (0.8 in Reddy et al.) the previous action is repeated."""

    def __init__(self, base: Pilot, p_repeat: float = 0.8) -> None:
        super().__init__(base)
        if not 0.0 <= p_repeat <= 1.0:
            raise ValueError(f"p_repeat must be in [0, 1]. Got {p_repeat}.")
        self.p_repeat = float(p_repeat)
        self._last: np.ndarray | None = None

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._last = None

    def act(self, observation: Any, info: dict) -> np.ndarray:
        action = np.asarray(self.base.act(observation, info), dtype=np.float32)
        if self._last is not None and self.rng.random() < self.p_repeat:
            return self._last.copy()
        self._last = action
        return action


class NoopPilot(Pilot):
    """Hands off the stick: always the zero action of ``action_dim``."""

    def __init__(self, action_dim: int = 2) -> None:
        if action_dim < 1:
            raise ValueError(f"action_dim must be positive. Got {action_dim}.")
        self.action_dim = int(action_dim)

    def act(self, observation: Any, info: dict) -> np.ndarray:
        return np.zeros(self.action_dim, dtype=np.float32)


class SensorLimitedPilot(_Wrapped):
    """The base pilot flies blind to some of the privileged state.

    ``hidden_keys`` are removed from ``info`` before the base pilot sees it, each replaced
    by ``fill(value)`` (NaN of the same shape by default; the canyon expert reads a NaN
    obstacle as "no obstacle known"). E.g. ``("obstacle_position", "obstacle_distance",
    "obstacle_boxes")`` gives a pilot that does not see obstacles; with ``hide_when`` they are
    hidden only on the steps where ``hide_when(info)`` is true (e.g. while the obstacle is
    farther than a sensor resolves it).
    """

    def __init__(
        self,
        base: Pilot,
        hidden_keys: Iterable[str],
        fill: Callable[[Any], Any] | None = None,
        hide_when: Callable[[dict], bool] | None = None,
    ) -> None:
        super().__init__(base)
        self.hidden_keys = tuple(hidden_keys)
        if not self.hidden_keys:
            raise ValueError("hidden_keys must name at least one info key to hide.")
        self.fill = fill or _nan_like
        self.hide_when = hide_when

    def act(self, observation: Any, info: dict) -> np.ndarray:
        if self.hide_when is not None and not self.hide_when(info):
            return self.base.act(observation, info)
        seen = {k: (self.fill(v) if k in self.hidden_keys else v) for k, v in info.items()}
        return self.base.act(observation, seen)


def _nan_like(value: Any) -> Any:
    """Unknown: NaN for floats and float arrays, 0 ("none") for integer codes."""
    if isinstance(value, np.ndarray) and value.dtype.kind == "f":
        return np.full_like(value, np.nan)
    if isinstance(value, float):
        return math.nan
    if isinstance(value, int) and not isinstance(value, bool):
        return 0
    return value

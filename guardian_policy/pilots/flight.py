"""One flight of a pilot in an environment: the loop every evaluation and report shares.

What an episode record holds beyond the common figures (``seed``, ``reward``, ``steps``,
``crash``, ``crash_cause``, ``distracted_fraction``) is what the env's ``info`` reports at
the episode's end: each entry of :data:`INFO_FIELDS` is recorded when the info carries its
key, so an env declares its figures by its info, and this loop names no env.

======================  ======================  =====  ======================================
record key              info key                type   reported by
======================  ======================  =====  ======================================
``caught``              ``waypoints_caught``    int    CanyonRun: waypoints caught
``total``               ``waypoints_total``     int    CanyonRun: waypoints in the canyon
``distance``            ``distance``            float  CanyonRun: metres along the centerline
``success``             ``success``             bool   ForestTarget: reached the chair
``max_deviation``       ``max_deviation``       float  ForestTarget: the paper's max(d) (m),
                                                       from the straight start -> chair line
``max_speed``           ``max_speed``           float  ForestTarget: the paper's max(v) (m/s)
``distance_to_target``  ``distance_to_target``  float  ForestTarget: metres left to the chair
``time``                ``time``                float  ForestTarget: flight time (s)
``start``               ``start_index``         int    ForestTarget: start point 0-3
``season``              ``season``              str    ForestTarget: the forest's palette
======================  ======================  =====  ======================================
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import numpy as np

from guardian_policy.pilots.base import GazeSample

_NO_GAZE = GazeSample(0.0, float("nan"), float("nan"), False)

#: ``(record key, info key, type)``: recorded from the last step's info when it holds the key.
INFO_FIELDS: tuple[tuple[str, str, type], ...] = (
    ("caught", "waypoints_caught", int),
    ("total", "waypoints_total", int),
    ("distance", "distance", float),
    ("success", "success", bool),
    ("max_deviation", "max_deviation", float),
    ("max_speed", "max_speed", float),
    ("distance_to_target", "distance_to_target", float),
    ("time", "time", float),
    ("start", "start_index", int),
    ("season", "season", str),
)


def info_figures(info: Mapping[str, Any]) -> dict[str, Any]:
    """The :data:`INFO_FIELDS` entries ``info`` reports, as record key -> plain Python value."""
    return {key: kind(info[src]) for key, src, kind in INFO_FIELDS if src in info}


class Transition(NamedTuple):
    """One control step of a flight, as :func:`fly` hands it to ``on_step``."""

    step: int
    observation: Any
    info: dict
    action: np.ndarray
    reward: float
    next_observation: Any
    next_info: dict
    terminated: bool
    truncated: bool


def fly(pilot: Any, env: Any, seed: int, *, options: Mapping[str, Any] | None = None,
        trace: bool = False, on_step: Callable[[Transition], None] | None = None
        ) -> tuple[dict[str, Any], dict | None]:
    """Fly ``pilot`` (``reset(seed)``, ``act(obs, info)``) in ``env`` from world ``seed``.

    Args:
        pilot: anything with ``reset(seed)`` and ``act(obs, info) -> action``.
        env: a gymnasium env.
        seed: the world seed of ``env.reset``.

    Keyword Args:
        options: ``env.reset`` options (e.g. ForestTarget's ``{"start": 2, "season":
            "winter"}``); None: none passed.
        trace: also return per-step arrays.
        on_step: called after every step with its :class:`Transition` (what an evaluator or
            an analysis collects beyond the record).

    Returns:
        ``(record, trace)``. ``record``: ``seed``, ``reward``, ``steps``, ``crash``,
        ``crash_cause``, then the :data:`INFO_FIELDS` the env's info reports (CanyonRun:
        ``caught``, ``total`` (waypoints), ``distance``; ForestTarget: ``success``,
        ``max_deviation``, ``max_speed``, ...), then ``distracted_fraction`` (share of steps
        the pilot reported ``distracted``).
        ``trace`` (with ``trace=True``): per-step arrays ``t`` (T,), ``action`` (T, A),
        ``gaze`` (T, 3) = (x, y, valid), ``distracted`` (T,), ``position`` (T, 3).
    """
    if options is not None and not isinstance(options, Mapping):
        raise TypeError(f"options must be a dict of env.reset options or None. Got {type(options).__name__}.")
    if options is None:
        obs, info = env.reset(seed=int(seed))
    else:
        obs, info = env.reset(seed=int(seed), options=dict(options))
    pilot.reset(int(seed))
    dt = float(getattr(env.unwrapped, "dt", 0.05))
    total, steps, distracted, done = 0.0, 0, 0, False
    log: dict[str, list] = {"t": [], "action": [], "gaze": [], "distracted": [], "position": []}
    while not done:
        action = np.asarray(pilot.act(obs, info), dtype=np.float32)
        is_distracted = bool(getattr(pilot, "distracted", False))
        distracted += is_distracted
        if trace:
            # scripted experts have no eyes: their gaze is an invalid sample
            g = pilot.gaze(steps * dt) if hasattr(pilot, "gaze") else _NO_GAZE
            log["t"].append(steps * dt)
            log["action"].append(action.astype(float))
            log["gaze"].append((g.x, g.y, g.valid))
            log["distracted"].append(is_distracted)
            log["position"].append(np.asarray(info.get("position", np.full(3, np.nan)), dtype=float))
        next_obs, reward, terminated, truncated, next_info = env.step(action)
        if on_step is not None:
            on_step(Transition(steps, obs, info, action, float(reward), next_obs, next_info,
                               bool(terminated), bool(truncated)))
        obs, info = next_obs, next_info
        total += float(reward)
        steps += 1
        done = terminated or truncated
    record = {
        "seed": int(seed),
        "reward": total,
        "steps": steps,
        "crash": bool(info.get("crash", False)),
        "crash_cause": str(info.get("crash_cause", "")),
        **info_figures(info),
        "distracted_fraction": distracted / max(steps, 1),
    }
    return record, ({k: np.asarray(v) for k, v in log.items()} if trace else None)

"""One flight of a pilot in an environment: the loop every evaluation and report shares."""

from __future__ import annotations

from typing import Any

import numpy as np

from guardian_policy.pilots.base import GazeSample

_NO_GAZE = GazeSample(0.0, float("nan"), float("nan"), False)


def fly(pilot: Any, env: Any, seed: int, *, trace: bool = False) -> tuple[dict[str, Any], dict | None]:
    """Fly ``pilot`` (``reset(seed)``, ``act(obs, info)``) in ``env`` from world ``seed``.

    Returns:
        ``(record, trace)``. ``record``: ``seed``, ``reward``, ``steps``, ``crash``,
        ``crash_cause``, ``caught``, ``total`` (waypoints), ``distance`` and
        ``distracted_fraction`` (share of steps the pilot reported ``distracted``).
        ``trace`` (with ``trace=True``): per-step arrays ``t`` (T,), ``action`` (T, A),
        ``gaze`` (T, 3) = (x, y, valid), ``distracted`` (T,), ``position`` (T, 3).
    """
    obs, info = env.reset(seed=int(seed))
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
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        steps += 1
        done = terminated or truncated
    record = {
        "seed": int(seed),
        "reward": total,
        "steps": steps,
        "crash": bool(info.get("crash", False)),
        "crash_cause": str(info.get("crash_cause", "")),
        "caught": int(info.get("waypoints_caught", 0)),
        "total": int(info.get("waypoints_total", 0)),
        "distance": float(info.get("distance", 0.0)),
        "distracted_fraction": distracted / max(steps, 1),
    }
    return record, ({k: np.asarray(v) for k, v in log.items()} if trace else None)

"""A privileged scripted pilot for ForestTarget: a lookahead direction-sampling planner.

It reads only ``info`` (the drone's state, the chair and ``info["obstacles"]``, the
nearest trees with their extent within 0.5 m of the drone's height band) and, every
control step:

1. inflates every tree to ``extent + drone_radius + margin`` and, for ``n_dirs``
   headings all around, measures the free distance along the ray from the drone;
2. among the headings free for ``min(lookahead, distance to the chair)``, takes the one
   with the least ``|angle to the chair| + smooth * |change from the last choice|`` (none
   free: the one with the longest free distance, slowly);
3. flies along it at ``cruise_speed``, slowed for the free distance (stopping distance
   at ``brake`` m/s^2), for turns away from the current velocity, and near the chair;
4. holds ``altitude`` and yaws towards the direction of flight (towards the chair when
   within ``face_chair_within``), at most the env's yaw rate.

Velocities are commanded in the heading frame and scaled as the env's action is, so the
defaults assume the env's default ``max_speed`` and ``max_yaw_rate_deg``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from guardian_policy.utils.angles import wrap_angle


class ForestExpert:
    """Privileged expert of :class:`~guardian_policy.envs.forest.forest_target.ForestTargetEnv`.

    Args:
        cruise_speed: speed in the open (m/s).
        lookahead: a heading must be free this far (m) (or up to the chair).
        margin: clearance (m) kept between the drone's collision cylinder and a tree.
        n_dirs: headings sampled all around.
        smooth: weight of the change of heading against the angle to the chair.
        brake: deceleration (m/s^2) assumed when slowing for the free distance.
        altitude: height (m) held above the ground.
        stop_radius: the expert slows to a stop this close to the chair (m).
        face_chair_within: within this distance (m) it yaws towards the chair.
        max_speed, max_yaw_rate_deg: the env's action scaling.
    """

    def __init__(self, cruise_speed: float = 2.0, lookahead: float = 6.0, margin: float = 0.45,
                 n_dirs: int = 72, smooth: float = 0.6, brake: float = 1.5,
                 altitude: float = 1.8, stop_radius: float = 1.0,
                 face_chair_within: float = 6.0,
                 max_speed: tuple[float, float, float] = (3.0, 1.5, 1.5),
                 max_yaw_rate_deg: float = 60.0) -> None:
        if not (n_dirs >= 8):
            raise ValueError(f"n_dirs must be at least 8. Got {n_dirs}.")
        for name, v in (("cruise_speed", cruise_speed), ("lookahead", lookahead),
                        ("brake", brake), ("altitude", altitude)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number. Got {v}.")
        self.cruise_speed, self.lookahead, self.margin = cruise_speed, lookahead, margin
        self.smooth, self.brake, self.altitude = smooth, brake, altitude
        self.stop_radius, self.face_chair_within = stop_radius, face_chair_within
        self.max_speed = np.asarray(max_speed, dtype=np.float64)
        self.max_yaw_rate = math.radians(max_yaw_rate_deg)
        a = 2 * np.pi * np.arange(n_dirs) / n_dirs
        self._offsets = wrap_angle(a)  # (D,) relative to the chair's bearing
        self._prev: float | None = None

    @classmethod
    def for_env(cls, env: Any, **kwargs: Any) -> ForestExpert:
        """The expert with ``env``'s action scaling (its ``action_scale``); ``kwargs`` as
        for the constructor."""
        scale = np.asarray(getattr(env, "unwrapped", env).action_scale, dtype=np.float64)
        kwargs.setdefault("max_speed", tuple(float(v) for v in scale[:3]))
        kwargs.setdefault("max_yaw_rate_deg", math.degrees(float(scale[3])))
        return cls(**kwargs)

    def reset(self, seed: int | None = None) -> None:
        """Forget the last choice (the expert is deterministic; ``seed`` is unused)."""
        self._prev = None

    def free_distance(self, p: np.ndarray, headings: np.ndarray, obstacles: np.ndarray,
                      drone_radius: float) -> np.ndarray:
        """Free distance (m, inf: unobstructed) from ``p`` ``(2,)`` along each heading
        ``(D,)`` (rad) past the inflated ``obstacles`` rows ``(x, y, extent)``."""
        u = np.stack([np.cos(headings), np.sin(headings)], axis=1)  # (D, 2)
        if len(obstacles) == 0:
            return np.full(len(headings), np.inf)
        oc = obstacles[:, :2] - p  # (K, 2)
        rad = obstacles[:, 2] + drone_radius + self.margin  # (K,)
        b = u @ oc.T  # (D, K)
        c = (oc * oc).sum(axis=1) - rad * rad  # (K,) < 0: already inside
        disc = b * b - c[None, :]
        with np.errstate(invalid="ignore"):
            t = b - np.sqrt(disc)
        hit = (disc >= 0) & (b > 0)
        # Inside an inflated tree: only headings away from it are free.
        t = np.where(c[None, :] < 0, np.where(b > 0, 0.0, np.inf), np.where(hit, t, np.inf))
        return np.maximum(t.min(axis=1), 0.0)

    def act(self, obs: dict[str, np.ndarray] | None, info: dict[str, Any]) -> np.ndarray:
        """Action ``(4,)`` float32 in [-1, 1] from the privileged ``info``.

        ``obs`` is accepted for the common ``act(obs, info)`` signature and not used.
        """
        p = np.asarray(info["position"], dtype=np.float64)
        v = np.asarray(info["velocity"], dtype=np.float64)
        yaw = float(info["attitude"][2])
        goal = np.asarray(info["target_position"], dtype=np.float64)[:2]
        rows = np.asarray(info["obstacles"])[: int(info["obstacles_num"])]
        obstacles = rows[:, [0, 1, 3]]  # extent with crowns just above or below
        r_d = float(info["drone_radius"])
        to_goal = goal - p[:2]
        dist = float(np.hypot(*to_goal))
        bearing = math.atan2(to_goal[1], to_goal[0])

        headings = bearing + self._offsets
        free = self.free_distance(p[:2], headings, obstacles, r_d)
        need = min(self.lookahead, max(dist - 0.5, 0.5))
        cost = np.abs(self._offsets)
        if self._prev is not None:
            cost = cost + self.smooth * np.abs(wrap_angle(headings - self._prev))
        ok = free >= need
        j = int(np.argmin(np.where(ok, cost, np.inf))) if ok.any() else int(np.argmax(free))
        heading = float(headings[j])
        self._prev = heading

        # Speed: cruise, slowed for the free distance, for turning and near the chair.
        speed = self.cruise_speed
        room = float(free[j]) - 0.3
        speed = min(speed, math.sqrt(2 * self.brake * max(room, 0.0)))
        speed = min(speed, 0.8 * max(dist - self.stop_radius, 0.0) + 0.1)
        vh = float(np.hypot(v[0], v[1]))
        if vh > 0.3:
            turn = abs(wrap_angle(heading - math.atan2(v[1], v[0])))
            speed *= 0.4 + 0.6 * max(math.cos(turn), 0.0)
        if not ok.any():
            speed = min(speed, 0.5)
        v_world = speed * np.array([math.cos(heading), math.sin(heading)])
        vz = 1.2 * (self.altitude - p[2])

        # Heading frame (forward, right); scale both together so the direction is kept.
        cy, sy = math.cos(yaw), math.sin(yaw)
        fwd = cy * v_world[0] + sy * v_world[1]
        right = sy * v_world[0] - cy * v_world[1]
        cmd = np.array([fwd, right, vz]) / self.max_speed
        k = max(abs(cmd[0]), abs(cmd[1]), 1.0)
        cmd[:2] /= k

        face = bearing if dist < self.face_chair_within else heading
        yaw_err = float(wrap_angle(face - yaw))  # counter-clockwise positive
        yaw_rate_right = -2.0 * yaw_err
        out = np.array([cmd[0], cmd[1], cmd[2], yaw_rate_right / self.max_yaw_rate])
        return np.clip(out, -1.0, 1.0).astype(np.float32)

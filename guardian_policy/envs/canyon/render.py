"""``rgb_array`` frames of CanyonRun: a ray-cast chase view beside a top-down map.

The chase view is ray-cast with the same Embree scene as the observation (one query per
frame, ~77k rays at the default size, a few milliseconds), shaded with a sun, height
tinting and distance fog; waypoints are drawn as yellow spheres. The map is rasterised
once per world and the trajectory, waypoints, obstacles and aircraft are drawn on it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from guardian_policy.envs.canyon.aircraft import Aircraft
from guardian_policy.envs.canyon.mesh import obstacle_mesh, terrain_mesh
from guardian_policy.envs.canyon.raycast import (
    GEOM_OBSTACLE,
    EmbreeScene,
    body_ray_directions,
    body_to_world,
    ray_spheres,
)
from guardian_policy.envs.canyon.world import CanyonWorld

_SUN = np.array([0.35, -0.45, 0.82]) / np.linalg.norm([0.35, -0.45, 0.82])
_SKY_TOP, _SKY_LOW = np.array([0.35, 0.55, 0.85]), np.array([0.80, 0.86, 0.93])
_ROCK_LOW, _ROCK_HIGH = np.array([0.45, 0.30, 0.20]), np.array([0.85, 0.62, 0.40])
_OBSTACLE = np.array([0.62, 0.22, 0.20])
_WAYPOINT = np.array([1.0, 0.85, 0.10])
_FAR = 2500.0  # render distance (m)


class Renderer:
    """Chase view ``(height, width)`` and a ``(height, height)`` map, side by side.

    Args:
        height, width: chase-view size in pixels; the frame is ``(height, width + height, 3)``.
        fov_h_deg: chase camera horizontal field of view (degrees).
    """

    def __init__(self, height: int = 240, width: int = 320, fov_h_deg: float = 90.0) -> None:
        self.h, self.w = height, width
        fov_v = math.degrees(2 * math.atan(math.tan(math.radians(fov_h_deg) / 2) * height / width))
        self._dirs = body_ray_directions(height, width, fov_h_deg, fov_v)
        self._focal = (width / 2) / math.tan(math.radians(fov_h_deg) / 2)
        self.world: CanyonWorld | None = None

    def set_world(self, world: CanyonWorld) -> None:
        """Rasterise the map of ``world`` (once per episode)."""
        self.world = world
        self.scene = EmbreeScene(terrain_mesh(world), obstacle_mesh(world))
        n = self.h
        pad = 200.0
        lo, hi = world.center.min(0) - pad, world.center.max(0) + pad
        span = float((hi - lo).max())
        self._map_lo, self._map_scale = lo, (n - 1) / span
        u = lo[0] + np.arange(n) / self._map_scale
        v = lo[1] + np.arange(n)[::-1] / self._map_scale
        gx, gy = np.meshgrid(u, v)
        pts = np.stack([gx.ravel(), gy.ravel()], 1)
        _, idx = cKDTree(world.center).query(pts)
        e = np.abs(np.einsum("ij,ij->i", pts - world.center[idx], world.normal[idx]))
        hw_floor, hw_top = world.half_width[idx, 0], world.half_width[idx, -1]
        frac = np.clip((e - hw_floor) / np.maximum(hw_top - hw_floor, 1.0), 0, 1)
        col = _ROCK_LOW[None] * (1 - frac[:, None]) + _ROCK_HIGH[None] * frac[:, None]
        col[e > hw_top] = (0.55, 0.62, 0.42)
        col[e < hw_floor] = (0.30, 0.36, 0.28)
        self._map = (col.reshape(n, n, 3) * 255).astype(np.uint8)
        for ob in world.obstacles:
            for b in ob.boxes:
                for s in np.linspace(b[0], b[1], 3):
                    for e_ in np.linspace(max(b[2], -200), min(b[3], 200), 12):
                        self._dot(self._map, world.to_world(s, e_, 0.0), 1, (150, 40, 40))

    def _to_map(self, p: np.ndarray) -> tuple[int, int]:
        col = int(round((p[0] - self._map_lo[0]) * self._map_scale))
        row = self.h - 1 - int(round((p[1] - self._map_lo[1]) * self._map_scale))
        return row, col

    def _dot(self, img: np.ndarray, p: np.ndarray, r: int, color: tuple[int, int, int]) -> None:
        row, col = self._to_map(p)
        img[max(row - r, 0):row + r + 1, max(col - r, 0):col + r + 1] = color

    def render(self, aircraft: Aircraft, trajectory: np.ndarray, waypoints: np.ndarray,
               waypoint_radius: float) -> np.ndarray:
        """Frame ``(height, width + height, 3)`` uint8.

        Args:
            trajectory: ``(T, 3)`` world positions flown so far.
            waypoints: ``(k, 3)`` waypoints still to be caught.
        """
        view = self._chase(aircraft, waypoints, waypoint_radius)
        m = self._map.copy()
        for p in trajectory[::2]:
            self._dot(m, p, 0, (250, 250, 250))
        for p in waypoints:
            self._dot(m, p, 1, (255, 215, 20))
        self._dot(m, aircraft.position, 2, (20, 60, 230))
        return np.concatenate([view, m], axis=1)

    def _chase(self, ac: Aircraft, waypoints: np.ndarray, radius: float) -> np.ndarray:
        # Camera behind and above the aircraft, rolling with it (as an arcade chase view).
        rot = body_to_world(ac.roll, ac.pitch, ac.heading)
        cam = ac.position - 45.0 * rot[:, 0] - 9.0 * rot[:, 2]
        dirs = self._dirs @ rot.T
        hit = self.scene.cast(np.broadcast_to(cam, dirs.shape), dirs, _FAR)
        t_mesh = np.where(hit["geomID"] >= 0, hit["tfar"], np.inf)
        near = waypoints[np.linalg.norm(waypoints - cam, axis=1) < _FAR] if len(waypoints) \
            else waypoints
        t_wp = ray_spheres(cam, dirs, near, radius * 1.5)
        up = np.clip(dirs[:, 2], 0, 1)[:, None]
        col = _SKY_LOW * (1 - up) + _SKY_TOP * up
        mesh = np.isfinite(t_mesh) & (t_mesh <= t_wp)
        if mesh.any():
            ng = hit["Ng"][mesh].astype(np.float64)
            ng /= np.linalg.norm(ng, axis=1, keepdims=True) + 1e-12
            ng *= -np.sign(np.einsum("ij,ij->i", ng, dirs[mesh]))[:, None]  # face the ray
            lam = 0.35 + 0.65 * np.clip(ng @ _SUN, 0, 1)
            z = cam[2] + t_mesh[mesh] * dirs[mesh, 2]
            frac = np.clip(z / 220.0, 0, 1)[:, None]
            base = _ROCK_LOW * (1 - frac) + _ROCK_HIGH * frac
            base[hit["geomID"][mesh] == GEOM_OBSTACLE] = _OBSTACLE
            fog = np.clip(t_mesh[mesh] / _FAR, 0, 1)[:, None] ** 1.5
            col[mesh] = (base * lam[:, None]) * (1 - fog) + _SKY_LOW * fog
        wp = np.isfinite(t_wp) & (t_wp < t_mesh)
        col[wp] = _WAYPOINT * (0.75 + 0.25 * np.clip(-dirs[wp, 2] + 0.5, 0, 1))[:, None]
        img = (np.clip(col, 0, 1) * 255).astype(np.uint8).reshape(self.h, self.w, 3)
        self._draw_aircraft(img, cam, rot, ac.position)
        return img

    def _draw_aircraft(self, img: np.ndarray, cam: np.ndarray, rot: np.ndarray,
                       pos: np.ndarray) -> None:
        # A flat delta planform (body frame, m), rasterised by a point-in-triangle test.
        tri_body = np.array([[8.0, 0.0, 0.0], [-5.0, -5.0, 0.0], [-5.0, 5.0, 0.0]])
        fin_body = np.array([[-1.0, 0.0, 0.0], [-5.0, 0.0, -3.5], [-5.0, 0.0, 0.0]])
        for tri, color in ((tri_body, (40, 45, 60)), (fin_body, (25, 25, 35))):
            rel = (pos + tri @ rot.T - cam) @ rot  # camera frame = body frame here
            if (rel[:, 0] <= 1.0).any():
                continue
            px = self.w / 2 + self._focal * rel[:, 1] / rel[:, 0]
            py = self.h / 2 + self._focal * rel[:, 2] / rel[:, 0]
            x0, x1 = int(max(px.min(), 0)), int(min(px.max() + 1, self.w))
            y0, y1 = int(max(py.min(), 0)), int(min(py.max() + 1, self.h))
            if x0 >= x1 or y0 >= y1:
                continue
            gx, gy = np.meshgrid(np.arange(x0, x1) + 0.5, np.arange(y0, y1) + 0.5)
            (ax, bx, cx), (ay, by, cy) = px, py
            d1 = (gx - bx) * (ay - by) - (ax - bx) * (gy - by)
            d2 = (gx - cx) * (by - cy) - (bx - cx) * (gy - cy)
            d3 = (gx - ax) * (cy - ay) - (cx - ax) * (gy - ay)
            neg = (d1 < 0) | (d2 < 0) | (d3 < 0)
            pos_ = (d1 > 0) | (d2 > 0) | (d3 > 0)
            img[y0:y1, x0:x1][~(neg & pos_)] = color

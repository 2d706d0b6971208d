"""``rgb_array`` frames of ForestTarget: a first-person view beside a top-down map.

The view is the observation camera's scene seen by a second :class:`Camera` at a larger
size (one Embree query per frame, the scene is shared). The map (the forest within 45 m
of the chair, north up) is rasterised once per world; the trajectory, the start, the
chair and the drone are drawn on it every frame.
"""

from __future__ import annotations

import math

import numpy as np

from guardian_policy.envs.forest.camera import Camera
from guardian_policy.envs.forest.world import CHAIR_COLOR, ForestWorld

MAP_HALF = 45.0  # m shown on each side of the chair


class Renderer:
    """Frames ``(rows, cols + rows, 3)`` uint8.

    Args:
        rows, cols: size of the first-person view (pixels); the map is ``rows x rows``.
        fov_h_deg: its horizontal field of view (degrees).
    """

    def __init__(self, rows: int, cols: int, fov_h_deg: float) -> None:
        self.cam = Camera(rows, cols, fov_h_deg)
        self.n = rows
        self._scale = (rows - 1) / (2 * MAP_HALF)  # px per m

    def _px(self, x: float, y: float) -> tuple[int, int]:
        return (int(round((MAP_HALF - y) * self._scale)),
                int(round((x + MAP_HALF) * self._scale)))

    def _disc(self, img: np.ndarray, x: float, y: float, r_m: float, color) -> None:
        row, col = self._px(x, y)
        r = max(r_m * self._scale, 0.8)
        k = int(math.ceil(r))
        r0, r1 = max(row - k, 0), min(row + k + 1, self.n)
        c0, c1 = max(col - k, 0), min(col + k + 1, self.n)
        if r0 >= r1 or c0 >= c1:
            return
        gr, gc = np.ogrid[r0:r1, c0:c1]
        mask = (gr - row) ** 2 + (gc - col) ** 2 <= r * r
        img[r0:r1, c0:c1][mask] = color

    def set_world(self, world: ForestWorld, camera: Camera) -> None:
        """Share ``camera``'s scene and rasterise the map of ``world``."""
        self.cam.share_scene(camera)
        m = np.empty((self.n, self.n, 3), dtype=np.uint8)
        m[:] = (np.asarray(world.palette.ground) * 200).astype(np.uint8)
        near = np.flatnonzero(np.abs(world.tree_xy).max(axis=1) < MAP_HALF + 4.0)
        for i in near:
            x, y = world.tree_xy[i]
            if world.has_crown[i]:
                self._disc(m, x, y, world.crown_radius[i],
                           (world.tree_color[i] * 230).astype(np.uint8))
        for i in near:
            self._disc(m, *world.tree_xy[i], world.trunk_radius[i], (60, 40, 25))
        self._disc(m, 0.0, 0.0, 0.8, (np.asarray(CHAIR_COLOR) * 255).astype(np.uint8))
        self._map = m

    def render(self, position: np.ndarray, cam_rotation: np.ndarray, trajectory: np.ndarray,
               start: np.ndarray) -> np.ndarray:
        view = self.cam.render(position, cam_rotation)
        view = (np.clip(view, 0.0, 1.0) * 255).astype(np.uint8).transpose(1, 2, 0)
        m = self._map.copy()
        self._disc(m, start[0], start[1], 0.7, (40, 90, 230))
        for p in trajectory:
            self._disc(m, p[0], p[1], 0.0, (250, 250, 250))
        self._disc(m, position[0], position[1], 0.6, (20, 20, 20))
        return np.concatenate([view, m], axis=1)

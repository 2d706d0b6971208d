"""The forward RGB camera of ForestTarget: a pinhole camera ray-cast with Embree.

One primary ray per pixel center through :class:`~guardian_policy.envs.canyon.raycast.EmbreeScene`
(the canyon's Embree wrapper, here holding one triangle soup), flat-shaded per face:

    lit_f  = base_f * (ambient + sky_light * (1 + n_z) / 2 + sun * max(0, n . s))
    pixel  = sky(d) + (lit_f - sky(d)) * exp(-t / fog_distance)      (a hit at distance t)
    pixel  = sky(d)                                                  (no hit within ``far``)

with ``n`` the face's outward unit normal, ``s`` the unit direction towards the sun and
``sky(d) = horizon + (zenith - horizon) * clip(d_z, 0, 1) ** 0.6`` for the ray's world
direction ``d``. Lighting does not depend on the view, so ``lit_f`` is computed once per
scene and a frame is one Embree query, one gather and the fog blend.

Camera frame: x forward (optical axis), y left, z up. Image row 0 is the top, column 0 the
left; pixel ``(r, c)`` looks along ``(1, (W/2 - c - 0.5) / f, (H/2 - r - 0.5) / f)`` with
the focal length ``f = (W/2) / tan(fov_h / 2)`` (pixels, square pixels).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from guardian_policy.envs.canyon.raycast import EmbreeScene
from guardian_policy.envs.forest.mesh import SceneMesh
from guardian_policy.envs.forest.world import Palette


@dataclass(frozen=True)
class Lighting:
    """Sun, sky and fog of a scene (colours linear RGB in [0, 1]).

    Attributes:
        sun_dir: ``(3,)`` unit vector towards the sun (world ENU).
        sun, sky_light, ambient: intensities of the three terms (see the module docstring).
        sky_horizon, sky_zenith: sky colours.
        fog_distance: distance (m) over which a surface fades to the sky by a factor e.
    """

    sun_dir: tuple[float, float, float]
    sun: float
    sky_light: float
    ambient: float
    sky_horizon: tuple[float, float, float]
    sky_zenith: tuple[float, float, float]
    fog_distance: float = 80.0

    @classmethod
    def from_palette(cls, palette: Palette, sun_azimuth: float, sun_elevation: float,
                     fog_distance: float = 80.0) -> Lighting:
        ce = math.cos(sun_elevation)
        d = (ce * math.cos(sun_azimuth), ce * math.sin(sun_azimuth), math.sin(sun_elevation))
        return cls(d, palette.sun, palette.sky_light, palette.ambient, palette.sky_horizon,
                   palette.sky_zenith, fog_distance)


def lambert(normals: np.ndarray, base: np.ndarray, light: Lighting) -> np.ndarray:
    """``(F, 3)`` lit colours of faces with unit ``normals`` ``(F, 3)`` and ``base`` colours."""
    s = np.asarray(light.sun_dir, dtype=np.float64)
    k = (light.ambient + light.sky_light * 0.5 * (1.0 + normals[:, 2])
         + light.sun * np.clip(normals @ s, 0.0, None))
    return np.clip(base * k[:, None], 0.0, 1.0)


def camera_rotation(yaw: float, tilt: float, body: np.ndarray | None = None) -> np.ndarray:
    """Camera -> world rotation ``(3, 3)``.

    ``body`` None: a gimbal holds the camera level, turned by ``yaw`` (rad, counter-
    clockwise from +x) and pitched down by ``tilt`` (rad). Otherwise the camera is fixed
    to the body (``body``: body -> world, FLU) and pitched down by ``tilt`` in it.
    """
    ct, st = math.cos(tilt), math.sin(tilt)
    pitch = np.array([[ct, 0.0, st], [0.0, 1.0, 0.0], [-st, 0.0, ct]])  # nose down by tilt
    if body is None:
        cy, sy = math.cos(yaw), math.sin(yaw)
        body = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return body @ pitch


class Camera:
    """Pinhole RGB camera over a :class:`~guardian_policy.envs.forest.mesh.SceneMesh`.

    Args:
        rows, cols: image size (pixels).
        fov_h_deg: horizontal field of view (degrees); the vertical one follows from the
            aspect ratio (square pixels).
        far: ray length (m); nothing farther is drawn (it reads as sky).
    """

    def __init__(self, rows: int, cols: int, fov_h_deg: float = 90.0, far: float = 300.0
                 ) -> None:
        for name, v in (("rows", rows), ("cols", cols)):
            if not (isinstance(v, int | np.integer) and v >= 1):
                raise ValueError(f"{name} must be a positive integer. Got {v!r}.")
        if not (math.isfinite(fov_h_deg) and 0.0 < fov_h_deg < 170.0):
            raise ValueError(f"fov_h_deg must be in (0, 170). Got {fov_h_deg}.")
        self.rows, self.cols, self.far = int(rows), int(cols), float(far)
        self.focal = (cols / 2) / math.tan(math.radians(fov_h_deg) / 2)
        self.fov_deg = (float(fov_h_deg),
                        math.degrees(2 * math.atan((rows / 2) / self.focal)))
        c = np.arange(cols) + 0.5
        r = np.arange(rows) + 0.5
        rr, cc = np.meshgrid(r, c, indexing="ij")
        d = np.stack([np.ones_like(rr), (cols / 2 - cc) / self.focal,
                      (rows / 2 - rr) / self.focal], axis=-1).reshape(-1, 3)
        self.dirs_cam = d / np.linalg.norm(d, axis=1, keepdims=True)  # (n, 3) float64
        self._dirs32 = self.dirs_cam.astype(np.float32)
        n = rows * cols
        self._origins = np.zeros((n, 3), dtype=np.float32)
        self._dists = np.full(n, self.far, dtype=np.float32)
        self.scene: EmbreeScene | None = None
        self._sky_key: bytes | None = None

    def set_scene(self, mesh: SceneMesh, light: Lighting) -> None:
        """Build the Embree scene and the per-face lit colours (once per world)."""
        tm = mesh.trimesh()
        self.scene = EmbreeScene(tm, None)
        normals = np.asarray(self.scene.face_normals[0], dtype=np.float64)
        lit = lambert(normals, mesh.base_color, light)
        # (3, F + 1), channel first; the extra column is read by missed rays (primID -1)
        # and weighted 0.
        self._lit = np.ascontiguousarray(np.concatenate([lit, np.zeros((1, 3))]).T,
                                         dtype=np.float32)
        self.light = light
        self._inv_fog = np.float32(1.0 / light.fog_distance)
        self._horizon = np.asarray(light.sky_horizon, dtype=np.float32)[:, None]
        self._zenith = np.asarray(light.sky_zenith, dtype=np.float32)[:, None]
        self._sky_key = None

    def share_scene(self, other: Camera) -> None:
        """Use ``other``'s Embree scene and lit colours (no rebuild)."""
        if other.scene is None:
            raise RuntimeError("share_scene: the other camera has no scene yet.")
        self.scene, self._lit, self.light = other.scene, other._lit, other.light
        self._inv_fog, self._horizon, self._zenith = other._inv_fog, other._horizon, other._zenith
        self._sky_key = None

    def _sky(self, up: np.ndarray) -> np.ndarray:
        """``(3, n)`` sky colour for rays with world z components ``up``."""
        u = np.clip(up, 0.0, 1.0) ** np.float32(0.6)
        return self._horizon + (self._zenith - self._horizon) * u[None, :]

    def render(self, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """``(3, rows, cols)`` float32 image in [0, 1] from ``position`` ``(3,)`` with the
        camera -> world ``rotation`` ``(3, 3)`` (see :func:`camera_rotation`)."""
        if self.scene is None:
            raise RuntimeError("Camera.set_scene must be called before render().")
        rot32 = np.asarray(rotation, dtype=np.float32)
        dirs = self._dirs32 @ rot32.T  # (n, 3) world
        # The sky depends only on the rays' world z: cached while the camera's
        # elevation pattern (the rotation's last row) stays the same, as on a gimbal.
        key = rot32[2].tobytes()
        if key != self._sky_key:
            self._sky_cache = self._sky(np.ascontiguousarray(dirs[:, 2]))
            self._sky_key = key
        sky = self._sky_cache
        self._origins[:] = position
        hit = self.scene.run(self._origins, dirs, self._dists)
        prim = hit["primID"]
        w = np.exp(hit["tfar"] * -self._inv_fog)
        w[prim < 0] = 0.0
        lit = self._lit[:, prim]  # (3, n); column -1 (zeros) for misses
        img = sky + (lit - sky) * w[None, :]
        return img.reshape(3, self.rows, self.cols)

    def project(self, points: np.ndarray, position: np.ndarray, rotation: np.ndarray
                ) -> np.ndarray:
        """Normalized image coordinates ``(k, 2)`` of world ``points`` ``(k, 3)``.

        ``(x, y) = (u / cols, v / rows)`` with ``(u, v)`` the pinhole projection in
        pixels (origin at the top-left corner of the image; the center of pixel
        ``(r, c)`` is ``(c + 0.5, r + 0.5)``), so x runs right and y down in [0, 1].
        Points behind the camera or outside the image read NaN.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        b = (pts - np.asarray(position, dtype=np.float64)) @ rotation  # camera frame
        out = np.full((len(pts), 2), np.nan)
        ahead = b[:, 0] > 1e-6
        if ahead.any():
            bx = b[ahead, 0]
            u = (self.cols / 2 - self.focal * b[ahead, 1] / bx) / self.cols
            v = (self.rows / 2 - self.focal * b[ahead, 2] / bx) / self.rows
            uv = np.stack([u, v], axis=1)
            ok = ((uv >= 0.0) & (uv <= 1.0)).all(axis=1)
            uv[~ok] = np.nan
            out[ahead] = uv
        return out

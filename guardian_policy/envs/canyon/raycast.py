"""Ray-cast "lidar image" of the canyon from the aircraft's pose (trimesh + embreex).

The image is ``(3, rows, cols)`` float32 in [0, 1]:

- channel 0: ``1 - distance / max_range`` of the first hit, 0 where nothing is hit
  within ``max_range``;
- channel 1: 1 where the first hit is a waypoint sphere;
- channel 2: 1 where the first hit is an obstacle.

With ``supersample = k > 1`` each pixel casts a ``k x k`` grid of rays spread evenly over
its cell (the pixel's angular footprint, one ray spacing wide) and reports the nearest
return (channel 0, as a lidar beam of that width does) and the share of its rays whose
first hit is a waypoint or an obstacle (channels 1 and 2, an anti-aliased segmentation):
a pillar narrower than the ray spacing, which single rays miss at a distance, shows as a
partly covered pixel. ``k = 1`` is the single ray per pixel above.

Row 0 looks up (``+fov_v / 2`` above the nose), column 0 looks left (``-fov_h / 2``), in
the aircraft's body frame, so the image rolls with the aircraft as a cockpit view does.

Rays are spaced evenly in azimuth and elevation, or, with ``foveation = k`` in [0, 1), on a
foveated grid of the same pixels, finer towards the boresight: along each axis the ray of
normalized index ``u`` in [-1, 1] (``u = 2 c / (cols - 1) - 1`` for column ``c``) looks at
``fov / 2 * w(u)`` with

    w(u) = u ((1 - k) + k u^2),

odd and increasing, ``w(+-1) = +-1``: the spacing is ``1 - k`` times the even one at the
boresight and ``1 + 2 k`` times it at the edges (k = 0.6: 0.4x and 2.2x).
:func:`project_to_image` inverts the same map, so gaze targets and saliency centers stay
in the image's own pixel coordinates.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from guardian_policy.envs.canyon.frames import body_to_world

GEOM_TERRAIN, GEOM_OBSTACLE = 0, 1
__all__ = ["EmbreeScene", "RayCaster", "body_ray_directions", "body_to_world",
           "foveation_unwarp", "foveation_warp", "project_to_image", "ray_spheres",
           "supersampled_ray_directions"]


def body_ray_directions(rows: int, cols: int, fov_h_deg: float, fov_v_deg: float,
                        foveation: float = 0.0) -> np.ndarray:
    """Unit ray directions ``(rows * cols, 3)`` in the body frame (x fwd, y right, z down).

    Rays are spaced evenly in azimuth and elevation, or on the foveated grid of the module
    docstring; row-major, row 0 at the top (the ``k = 1`` case of
    :func:`supersampled_ray_directions`).
    """
    return supersampled_ray_directions(rows, cols, fov_h_deg, fov_v_deg, 1, foveation)


def foveation_warp(u: np.ndarray, foveation: float) -> np.ndarray:
    """``w(u) = u ((1 - k) + k u^2)`` of the module docstring, ``u`` in [-1, 1]."""
    return u * ((1.0 - foveation) + foveation * u * u)


def foveation_unwarp(s: float | np.ndarray, foveation: float) -> float | np.ndarray:
    """The ``u`` with ``w(u) = s`` (any real ``s``: ``w`` is odd and increasing on the
    reals), by Newton's method from ``u = s``: ``w' >= 1 - k > 0`` and ``w`` is convex for
    ``u > 0`` (concave below), so after its first step Newton's iterates approach the root
    monotonically from the far side of it. A NaN ``s`` (a point out of view) stays NaN
    and does not hold the others' iteration. A Python float is solved in plain floats (the
    env projects a few points every step), with the same arithmetic as an array."""
    k = float(foveation)
    if isinstance(s, float):
        def converged(step: float, u: float) -> bool:
            return not abs(step) > 1e-15 * max(1.0, abs(u))  # NaN compares False
    else:
        def converged(step: np.ndarray, u: np.ndarray) -> bool:
            return not np.any(np.abs(step) > 1e-15 * np.maximum(1.0, np.abs(u)))
    u = s
    for _ in range(60):
        step = (u * ((1.0 - k) + k * u * u) - s) / ((1.0 - k) + 3.0 * k * u * u)
        u = u - step
        if converged(step, u):
            break
    return u


def _axis_angles(n: int, fov_deg: float, foveation: float, k: int, descending: bool
                 ) -> np.ndarray:
    """``(n, k)`` ray angles (rad) of one image axis: each pixel's ``k`` sub-rays at offsets
    ``(j + 0.5) / k - 0.5`` pixel spacings from its own ray (in ``u`` on a foveated grid,
    so a sub-ray stays inside its pixel's cell)."""
    half = math.radians(fov_deg) / 2
    off = (np.arange(k) + 0.5) / k - 0.5
    sign = -1.0 if descending else 1.0
    if foveation == 0.0:
        # kept as the even grid has always been computed, for bit-identical images
        d = math.radians(fov_deg) / (n - 1) if n > 1 else math.radians(fov_deg)
        deg = np.linspace(sign * -fov_deg / 2, sign * fov_deg / 2, n)
        return np.radians(deg)[:, None] + sign * off[None, :] * d
    du = 2.0 / (n - 1) if n > 1 else 2.0
    u = (np.linspace(-1.0, 1.0, n) if n > 1 else np.zeros(1))[:, None] + off[None, :] * du
    return sign * half * foveation_warp(u, foveation)


def supersampled_ray_directions(rows: int, cols: int, fov_h_deg: float, fov_v_deg: float,
                                k: int, foveation: float = 0.0) -> np.ndarray:
    """Unit directions ``(rows * cols * k * k, 3)``: pixel by pixel (the order of
    :func:`body_ray_directions`), each pixel's ``k x k`` rays at azimuth and elevation offsets
    ``(j + 0.5) / k - 0.5`` ray spacings (j = 0..k-1) from its own ray."""
    az = _axis_angles(cols, fov_h_deg, foveation, k, descending=False)  # (cols, k)
    el = _axis_angles(rows, fov_v_deg, foveation, k, descending=True)  # (rows, k), top first
    # (rows, cols, k, k): pixel (r, c), sub-ray (i, j) at elevation offset i, azimuth j
    el_g = el[:, None, :, None]
    az_g = az[None, :, None, :]
    el_g, az_g = np.broadcast_arrays(el_g, az_g)
    d = np.stack([np.cos(el_g) * np.cos(az_g), np.cos(el_g) * np.sin(az_g), -np.sin(el_g)],
                 axis=-1)
    return d.reshape(-1, 3)


def project_to_image(points_world: np.ndarray, position: np.ndarray, roll: float,
                     pitch: float, heading: float, fov_deg: tuple[float, float], rows: int,
                     cols: int, rotation: np.ndarray | None = None,
                     foveation: float = 0.0) -> np.ndarray:
    """Normalized image coordinates ``(n, 2)`` of world points in the ray image.

    The inverse of :func:`body_ray_directions`: a point's body-frame azimuth and
    elevation give a fractional column ``c`` and row ``r`` (column ``c`` looks along
    the azimuth of ray column ``c``, likewise rows), and the result is
    ``((c + 0.5) / cols, (r + 0.5) / rows)``: origin top-left, x right, y down, so a
    point on the ray of pixel ``(r, c)`` lands on that pixel's center. Points behind
    the aircraft (body x <= 0) or outside ``[0, 1]`` (more than half a ray spacing
    beyond the outermost rays) read NaN.

    Args:
        points_world: ``(n, 3)`` world ENU points (m).
        position: ``(3,)`` aircraft world position (m).
        roll, pitch, heading: attitude (rad), as :func:`body_to_world` takes them.
        fov_deg: ``(horizontal, vertical)`` field of view (degrees).
        rows, cols: image size.
        rotation: the body->world matrix of that attitude, when the caller has it.
        foveation: the grid's ``k`` (module docstring); 0: evenly spaced rays.
    """
    rot = body_to_world(roll, pitch, heading) if rotation is None else rotation
    fov_h, fov_v = math.radians(fov_deg[0]), math.radians(fov_deg[1])
    # Ray spacing as np.linspace spaces them (one ray: at the first angle).
    d_az = fov_h / (cols - 1) if cols > 1 else 1.0
    d_el = fov_v / (rows - 1) if rows > 1 else 1.0
    pts = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    if len(pts) <= 4:
        # A few points (the env's gaze targets, every step): plain floats are cheaper
        # than a dozen numpy calls.
        out = np.full((len(pts), 2), np.nan)
        px, py, pz = float(position[0]), float(position[1]), float(position[2])
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rot.tolist()
        k = float(foveation)
        for i, (x, y, z) in enumerate(pts.tolist()):
            x, y, z = x - px, y - py, z - pz
            bx, by, bz = (x * r00 + y * r10 + z * r20, x * r01 + y * r11 + z * r21,
                          x * r02 + y * r12 + z * r22)
            if not bx > 0.0:  # behind, or NaN
                continue
            az, el = math.atan2(by, bx), math.atan2(-bz, math.hypot(bx, by))
            if k == 0.0:
                u = ((az + 0.5 * fov_h) / d_az + 0.5) / cols
                v = ((0.5 * fov_v - el) / d_el + 0.5) / rows
            else:  # as the array path below
                u = ((foveation_unwarp(az / (fov_h / 2), k) + 1.0) / 2.0 * (cols - 1) + 0.5) / cols
                v = ((foveation_unwarp(-el / (fov_v / 2), k) + 1.0) / 2.0 * (rows - 1) + 0.5) / rows
            if 0.0 <= u <= 1.0 and 0.0 <= v <= 1.0:
                out[i] = u, v
        return out
    b = (pts - position) @ rot
    az = np.arctan2(b[:, 1], b[:, 0])
    el = np.arctan2(-b[:, 2], np.hypot(b[:, 0], b[:, 1]))
    out = np.empty((len(b), 2))
    if foveation == 0.0:
        out[:, 0] = ((az + 0.5 * fov_h) / d_az + 0.5) / cols
        out[:, 1] = ((0.5 * fov_v - el) / d_el + 0.5) / rows
    else:  # the fractional pixel index whose foveated ray looks along each angle
        for j, (angle, half, n) in enumerate(((az, fov_h / 2, cols), (-el, fov_v / 2, rows))):
            u = foveation_unwarp(angle / half, float(foveation))
            out[:, j] = ((u + 1.0) / 2.0 * (n - 1) + 0.5) / n
    bad = (b[:, 0] <= 0.0) | (out < 0.0).any(axis=1) | (out > 1.0).any(axis=1)
    out[bad] = np.nan  # NaN points stay NaN: they fail no comparison but are not in view
    return out


class EmbreeScene:
    """Terrain and obstacle meshes in one Embree scene; geometry id 0 terrain, 1 obstacles."""

    def __init__(self, terrain: trimesh.Trimesh, obstacles: trimesh.Trimesh | None) -> None:
        self._scene = rtcore_scene.EmbreeScene()
        TriangleMesh(self._scene, terrain.vertices[terrain.faces].astype(np.float32))
        self.face_normals = [terrain.face_normals]
        if obstacles is not None:
            TriangleMesh(self._scene, obstacles.vertices[obstacles.faces].astype(np.float32))
            self.face_normals.append(obstacles.face_normals)

    def run(self, origins: np.ndarray, directions: np.ndarray, dists: np.ndarray
            ) -> dict[str, np.ndarray]:
        """:meth:`cast` without conversions: contiguous float32 ``(n, 3)`` inputs and the
        ray lengths ``dists`` ``(n,)`` float32 (copied, Embree writes into its input)."""
        return self._scene.run(origins, directions, dists=dists.copy(), output=1)

    def cast(self, origins: np.ndarray, directions: np.ndarray, max_range: float
             ) -> dict[str, np.ndarray]:
        """One batched Embree query. Returns ``tfar`` (m, ``max_range`` when missed),
        ``geomID`` and ``primID`` (``-1`` when missed), each ``(n,)``."""
        dists = np.full(len(directions), max_range, dtype=np.float32)
        return self._scene.run(np.ascontiguousarray(origins, dtype=np.float32),
                               np.ascontiguousarray(directions, dtype=np.float32),
                               dists=dists, output=1)


def ray_spheres(origin: np.ndarray, directions: np.ndarray, centers: np.ndarray,
                radius: float) -> np.ndarray:
    """Distance along each ray to the nearest of ``centers`` (``(k, 3)``), inf if none.

    Waypoints are tested analytically rather than meshed, so caught ones simply drop out
    of the list instead of forcing an Embree scene rebuild.
    """
    if len(centers) == 0:
        return np.full(len(directions), np.inf)
    oc = centers - origin  # (k, 3)
    b = directions @ oc.T  # (n, k)
    disc = b * b - (np.einsum("ij,ij->i", oc, oc) - radius * radius)[None, :]
    with np.errstate(invalid="ignore"):
        t = b - np.sqrt(disc)
    t = np.where((disc >= 0) & (t > 0), t, np.inf)
    return t.min(axis=1)


class RayCaster:
    """The observation image of :mod:`guardian_policy.envs.canyon`.

    Args:
        rows, cols: image size.
        fov_h_deg, fov_v_deg: horizontal and vertical field of view (degrees).
        max_range: ray length (m); farther surfaces read as 0.
        supersample: rays per pixel along each axis (``k``; ``k * k`` rays a pixel, see the
            module docstring); 1: one ray a pixel.
        foveation: the foveated grid's ``k`` in [0, 1) (module docstring); 0: evenly spaced.
    """

    def __init__(self, rows: int = 19, cols: int = 33, fov_h_deg: float = 120.0,
                 fov_v_deg: float = 60.0, max_range: float = 800.0, supersample: int = 1,
                 foveation: float = 0.0) -> None:
        if not (isinstance(supersample, int | np.integer) and supersample >= 1):
            raise ValueError(f"supersample must be a positive integer. Got {supersample!r}.")
        if isinstance(foveation, bool) or not (isinstance(foveation, int | float | np.floating)
                                               and 0.0 <= foveation < 1.0):
            raise ValueError(f"foveation must be a number in [0, 1). Got {foveation!r}.")
        self.rows, self.cols, self.max_range = rows, cols, float(max_range)
        self.supersample = int(supersample)
        self.foveation = float(foveation)
        self.dirs_body = supersampled_ray_directions(rows, cols, fov_h_deg, fov_v_deg,
                                                     self.supersample, self.foveation)  # (n, 3)
        self._dirs32 = self.dirs_body.astype(np.float32)
        self._origins = np.zeros_like(self._dirs32)
        self._dists = np.full(len(self._dirs32), self.max_range, dtype=np.float32)
        self.scene: EmbreeScene | None = None

    def set_scene(self, scene: EmbreeScene) -> None:
        self.scene = scene

    def image(self, position: np.ndarray, rotation: np.ndarray, waypoints: np.ndarray,
              waypoint_radius: float) -> np.ndarray:
        """Cast from ``position`` ``(3,)`` with body->world ``rotation`` ``(3, 3)``.

        Args:
            waypoints: ``(k, 3)`` world centers of the waypoints still to be caught.

        Returns:
            ``(3, rows, cols)`` float32 image (see the module docstring).
        """
        if self.scene is None:
            raise RuntimeError("RayCaster.set_scene must be called before image().")
        # float32 throughout the mesh part (Embree's type), buffers reused across steps.
        dirs = self._dirs32 @ rotation.T.astype(np.float32)  # (n, 3) world
        self._origins[:] = position
        hit = self.scene.run(self._origins, dirs, self._dists)
        # A missed ray keeps tfar = max_range, which the depth channel maps to 0 as it
        # maps a miss; waypoint hits overwrite t where they are nearer than the mesh.
        t = hit["tfar"]
        obstacle = hit["geomID"] == GEOM_OBSTACLE
        img = np.zeros((3, len(t)), dtype=np.float32)
        r = float(waypoint_radius)
        reach2 = (self.max_range + r) ** 2
        px, py, pz = float(position[0]), float(position[1]), float(position[2])
        fx, fy, fz = float(rotation[0, 0]), float(rotation[1, 0]), float(rotation[2, 0])
        # Plain floats per waypoint (a handful within range): cheaper than numpy calls.
        for cx, cy, cz in np.asarray(waypoints, dtype=np.float64).reshape(-1, 3).tolist():
            ox, oy, oz = cx - px, cy - py, cz - pz
            d2 = ox * ox + oy * oy + oz * oz
            if not (d2 < reach2 and ox * fx + oy * fy + oz * fz > -r):
                continue  # out of range or behind
            dist = math.sqrt(d2)
            # Only the rays inside the sphere's angular radius can hit it.
            cos_max = math.sqrt(max(1.0 - (r / dist) ** 2, 0.0)) if dist > r else -1.0
            axis = np.array([ox / dist, oy / dist, oz / dist], dtype=np.float32)
            idx = np.flatnonzero(dirs @ axis >= cos_max)
            if not len(idx):
                continue
            d = dirs[idx].astype(np.float64)
            b = d[:, 0] * ox + d[:, 1] * oy + d[:, 2] * oz
            disc = b * b - (d2 - r * r)
            with np.errstate(invalid="ignore"):
                t_hit = b - np.sqrt(disc)
            t_wp = t_hit.astype(np.float32)  # compared in Embree's type, as t is stored
            nearer = (disc >= 0) & (t_hit > 0) & (t_wp < self.max_range) & (t_wp < t[idx])
            if nearer.any():
                j = idx[nearer]
                t[j] = t_wp[nearer]
                img[1, j] = 1.0
                obstacle[j] = False
        img[2] = obstacle
        np.subtract(1.0, t / np.float32(self.max_range), out=img[0])
        if self.supersample > 1:  # per pixel: nearest return, shares of waypoint / obstacle rays
            sub = img.reshape(3, self.rows * self.cols, self.supersample ** 2)
            img = np.concatenate([sub[:1].max(axis=2), sub[1:].mean(axis=2, dtype=np.float32)])
        return img.reshape(3, self.rows, self.cols)

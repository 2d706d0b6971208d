"""Procedural, seeded canyon worlds: centerline, walls and floor, obstacles, waypoints.

Frames used throughout CanyonRun:

- **world**: east-north-up, metres. ``x`` east, ``y`` north, ``z`` up; ``z = 0`` is the
  nominal canyon floor level. Headings are measured clockwise from north (JSBSim's
  ``psi``), so a heading ``psi`` points along ``(sin psi, cos psi)``.
- **canyon**: ``(s, e, h)`` with ``s`` the arc length along the centerline (m), ``e`` the
  lateral offset from it (m, positive to the right when flying towards increasing ``s``)
  and ``h`` the height above the local floor (m).

The collision tests in :meth:`CanyonWorld.collision` and the triangle mesh handed to the
ray caster come from the same samples, so what the rays see is what the aircraft hits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

MODES = ("regular", "narrow", "gaps")

#: obstacle kind codes, as reported in ``info["obstacle_kind"]``
OBSTACLE_NONE, OBSTACLE_PILLAR, OBSTACLE_BEAM, OBSTACLE_GAP_WALL = 0, 1, 2, 3
MAX_BOXES_PER_OBSTACLE = 4

_DS = 20.0  # centerline sample spacing (m)
_LEVELS = np.array([0.0, 0.25, 0.5, 0.75, 1.0])  # wall profile levels, fraction of depth
_PLATEAU = 400.0  # width of the flat rim beyond each wall top (m)
_BURY = 10.0  # obstacle parts reaching into rock extend this far (m)


@dataclass(frozen=True)
class ModeParams:
    """Shape of the canyon for one mode (all lengths in metres)."""

    half_width_floor: tuple[float, float]
    half_width_top: tuple[float, float]
    depth: tuple[float, float]
    max_curvature: float  # 1/m
    obstacle_prob: float
    kinds: tuple[int, ...]


MODE_PARAMS: dict[str, ModeParams] = {
    "regular": ModeParams((60.0, 80.0), (110.0, 150.0), (170.0, 220.0), 1 / 2500,
                          0.4, (OBSTACLE_PILLAR, OBSTACLE_BEAM)),
    "narrow": ModeParams((34.0, 44.0), (60.0, 80.0), (170.0, 220.0), 1 / 2500,
                         0.5, (OBSTACLE_BEAM,)),
    "gaps": ModeParams((60.0, 80.0), (110.0, 150.0), (170.0, 220.0), 1 / 3000,
                       1.0, (OBSTACLE_GAP_WALL,)),
}


@dataclass
class Obstacle:
    """One obstacle: up to four boxes in the canyon frame.

    Attributes:
        kind: one of the ``OBSTACLE_*`` codes.
        boxes: ``(k, 6)`` rows ``(s_min, s_max, e_min, e_max, h_min, h_max)`` in metres.
    """

    kind: int
    boxes: np.ndarray

    @property
    def s_min(self) -> float:
        return float(self.boxes[:, 0].min())

    @property
    def s_max(self) -> float:
        return float(self.boxes[:, 1].max())


def _smooth_noise(rng: np.random.Generator, s: np.ndarray, wavelengths: tuple[float, ...]
                  ) -> np.ndarray:
    """A smooth signal in [-1, 1] along ``s``: random-phase sinusoids, one per wavelength."""
    amps = np.asarray(wavelengths, dtype=np.float64)
    out = np.zeros_like(s)
    for wl, amp in zip(wavelengths, amps, strict=True):
        out += amp * np.sin(2 * np.pi * s / wl + rng.uniform(0, 2 * np.pi))
    return out / amps.sum()


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


@dataclass
class CanyonWorld:
    """A generated canyon. Build with :meth:`generate`; arrays are indexed by sample.

    Attributes:
        mode: ``"regular"``, ``"narrow"`` or ``"gaps"``.
        s: ``(N,)`` arc length of the centerline samples (m), spacing 20 m.
        center: ``(N, 2)`` world xy of the centerline (m).
        tangent: ``(N, 2)`` unit tangent; ``normal``: ``(N, 2)`` unit right normal.
        floor: ``(N,)`` world z of the floor (m); ``depth``: ``(N,)`` rim height above it.
        half_width: ``(N, 5)`` wall half-width (m) at heights ``_LEVELS * depth``.
        waypoints: ``(W, 3)`` world positions; ``waypoints_canyon``: ``(W, 3)`` as (s, e, h).
        obstacles: list of :class:`Obstacle`, sorted by ``s``.
    """

    mode: str
    s: np.ndarray
    center: np.ndarray
    tangent: np.ndarray
    normal: np.ndarray
    floor: np.ndarray
    depth: np.ndarray
    half_width: np.ndarray
    waypoints: np.ndarray
    waypoints_canyon: np.ndarray
    obstacles: list[Obstacle] = field(default_factory=list)

    # ------------------------------------------------------------------ generation
    @classmethod
    def generate(cls, seed: int, mode: str = "regular", *, length: float = 10_000.0,
                 waypoint_spacing: float = 400.0, first_waypoint: float = 500.0,
                 last_waypoint: float | None = None, obstacles: bool = True,
                 start_back: float = 300.0) -> CanyonWorld:
        """Generate the canyon of ``seed`` (same seed and arguments -> same world).

        Args:
            seed: any non-negative integer.
            mode: one of :data:`MODES`.
            length: centerline length ahead of ``s = 0`` (m); the canyon is closed there.
            waypoint_spacing: along-track distance between waypoints (m).
            first_waypoint: ``s`` of the first waypoint (m).
            last_waypoint: no waypoint beyond this ``s`` (m); default ``length - 1000``.
            obstacles: place obstacles between waypoints.
            start_back: centerline length kept behind ``s = 0`` (m).
        """
        if mode not in MODE_PARAMS:
            raise ValueError(f"mode must be one of {MODES}. Got {mode!r}.")
        p = MODE_PARAMS[mode]
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), MODES.index(mode)]))
        s = np.arange(-start_back, length + _DS / 2, _DS)

        # Curvature: smooth noise, faded in so the first few hundred metres are straight.
        kappa = p.max_curvature * _smooth_noise(rng, s, (900.0, 1500.0, 2600.0, 4100.0))
        kappa *= _smoothstep((s - 200.0) / 500.0) / 0.85
        kappa = np.clip(kappa, -p.max_curvature, p.max_curvature)
        psi = rng.uniform(0, 2 * np.pi) + np.concatenate([[0.0], np.cumsum(kappa[:-1] * _DS)])
        tangent = np.stack([np.sin(psi), np.cos(psi)], axis=1)
        normal = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)  # right of travel
        center = np.concatenate([[[0.0, 0.0]], np.cumsum(tangent[:-1] * _DS, axis=0)])
        center -= center[np.searchsorted(s, 0.0)]

        floor = 25.0 * _smooth_noise(rng, s, (1800.0, 3100.0))
        lerp = lambda lo_hi, u: lo_hi[0] + (lo_hi[1] - lo_hi[0]) * u  # noqa: E731
        depth = lerp(p.depth, 0.5 + 0.5 * _smooth_noise(rng, s, (1400.0, 2700.0)))
        hw_floor = lerp(p.half_width_floor, 0.5 + 0.5 * _smooth_noise(rng, s, (700.0, 1900.0)))
        hw_top = lerp(p.half_width_top, 0.5 + 0.5 * _smooth_noise(rng, s, (800.0, 2300.0)))
        # Concave walls (steep at the bottom) plus a few metres of per-level roughness.
        profile = _LEVELS ** 1.4
        half_width = hw_floor[:, None] + (hw_top - hw_floor)[:, None] * profile[None, :]
        rough = np.stack([_smooth_noise(rng, s, (160.0, 330.0)) for _ in _LEVELS], axis=1)
        half_width = half_width + 5.0 * rough * np.array([0.3, 1.0, 1.0, 1.0, 0.5])

        world = cls(mode, s, center, tangent, normal, floor, depth, half_width,
                    np.zeros((0, 3)), np.zeros((0, 3)))
        world._place_waypoints_and_obstacles(
            rng, p, waypoint_spacing, first_waypoint,
            length - 1000.0 if last_waypoint is None else last_waypoint, obstacles)
        return world

    def _place_waypoints_and_obstacles(self, rng: np.random.Generator, p: ModeParams,
                                       spacing: float, first: float, last: float,
                                       with_obstacles: bool) -> None:
        s_w = np.arange(first, last + 1e-6, spacing)
        wps = []
        e_prev, frac_prev = 0.0, 0.55
        for sw in s_w:
            d = self.depth_at(sw)
            # Heights stay within 0.4-0.8 of the depth; consecutive waypoints differ by at
            # most ~20 m in height and 30 m laterally, what the aircraft can fly in time.
            frac = float(np.clip(frac_prev + rng.uniform(-0.1, 0.1), 0.4, 0.8))
            h = frac * d
            lim = 0.45 * self.half_width_at(sw, h)
            e = float(np.clip(e_prev + rng.uniform(-30.0, 30.0), -lim, lim))
            wps.append((sw, e, h))
            e_prev, frac_prev = e, frac
        self.waypoints_canyon = np.asarray(wps, dtype=np.float64).reshape(-1, 3)
        self.waypoints = np.array([self.to_world(*w) for w in self.waypoints_canyon]
                                  ).reshape(-1, 3)
        self.obstacles = []
        if not with_obstacles:
            return
        for a, b in zip(self.waypoints_canyon[:-1], self.waypoints_canyon[1:], strict=True):
            if rng.uniform() >= p.obstacle_prob:
                continue
            so = 0.5 * (a[0] + b[0])
            e_line, h_line = 0.5 * (a[1] + b[1]), 0.5 * (a[2] + b[2])
            kind = p.kinds[rng.integers(len(p.kinds))]
            self.obstacles.append(self._make_obstacle(rng, kind, so, e_line, h_line))

    def _make_obstacle(self, rng: np.random.Generator, kind: int, so: float, e_line: float,
                       h_line: float) -> Obstacle:
        # Every obstacle's edge lies 4-14 m beside the straight line between its two
        # waypoints: sloppy flying of that line hits it, careful flying passes, and
        # there is always a passage of at least ``free`` metres on one side.
        d = self.depth_at(so)
        hw_mid = self.half_width_at(so, h_line)
        hw_top = self.half_width_at(so, d)
        wide = hw_top + _BURY + 30.0
        free = 50.0
        if kind == OBSTACLE_PILLAR:
            a = rng.uniform(10.0, 15.0)
            e = e_line + rng.choice([-1.0, 1.0]) * (a + rng.uniform(4.0, 14.0))
            free_l, free_r = e - a + hw_mid, hw_mid - e - a
            if max(free_l, free_r) < free:
                e = e + (free - free_l) if free_l >= free_r else e - (free - free_r)
            boxes = [(so - a, so + a, e - a, e + a, -_BURY, d + 10.0)]
        elif kind == OBSTACLE_BEAM:
            b = rng.uniform(8.0, 14.0)
            hc = h_line + rng.choice([-1.0, 1.0]) * (b + rng.uniform(4.0, 14.0))
            below, above = hc - b, d - hc - b
            if max(below, above) < free:
                hc = hc + (free - below) if below >= above else hc - (free - above)
            boxes = [(so - 8.0, so + 8.0, -wide, wide, hc - b, hc + b)]
        elif kind == OBSTACLE_GAP_WALL:
            we, wh = 30.0, 24.0
            ec = e_line + rng.uniform(-12.0, 12.0)
            hc = h_line + rng.uniform(-10.0, 10.0)
            lim = self.half_width_at(so, hc) - we - 8.0
            ec = float(np.clip(ec, -lim, lim))
            t = (so - 6.0, so + 6.0)
            boxes = [(*t, -wide, wide, -_BURY, hc - wh),
                     (*t, -wide, wide, hc + wh, d + 10.0),
                     (*t, -wide, ec - we, hc - wh, hc + wh),
                     (*t, ec + we, wide, hc - wh, hc + wh)]
        else:
            raise ValueError(f"kind must be one of 1, 2, 3. Got {kind}.")
        return Obstacle(kind, np.asarray(boxes, dtype=np.float64))

    # ------------------------------------------------------------------ queries
    def _index(self, s: float) -> tuple[int, float]:
        u = (s - self.s[0]) / _DS
        i = min(max(int(math.floor(u)), 0), self.s.size - 2)
        return i, min(max(u - i, 0.0), 1.0)

    def depth_at(self, s: float) -> float:
        i, t = self._index(s)
        return float(self.depth[i] + t * (self.depth[i + 1] - self.depth[i]))

    def floor_at(self, s: float) -> float:
        i, t = self._index(s)
        return float(self.floor[i] + t * (self.floor[i + 1] - self.floor[i]))

    def half_width_at(self, s: float, h: float) -> float:
        """Wall half-width (m) at along-track ``s`` and height ``h`` above the floor."""
        i, t = self._index(s)
        d = self.depth[i] + t * (self.depth[i + 1] - self.depth[i])
        row = self.half_width[i] + t * (self.half_width[i + 1] - self.half_width[i])
        return float(np.interp(h / d, _LEVELS, row))

    def frame_at(self, s: float) -> tuple[np.ndarray, np.ndarray, float]:
        """Centerline xy ``(2,)``, unit right normal ``(2,)`` and floor z at ``s``."""
        i, t = self._index(s)
        c = self.center[i] + t * (self.center[i + 1] - self.center[i])
        nrm = self.normal[i] + t * (self.normal[i + 1] - self.normal[i])
        nrm = nrm / math.hypot(nrm[0], nrm[1])
        return c, nrm, float(self.floor[i] + t * (self.floor[i + 1] - self.floor[i]))

    def heading_at(self, s: float) -> float:
        """Centerline heading (rad, clockwise from north) at ``s``."""
        i, t = self._index(s)
        tx, ty = self.tangent[i] + t * (self.tangent[i + 1] - self.tangent[i])
        return math.atan2(tx, ty)

    def to_world(self, s: float, e: float, h: float) -> np.ndarray:
        """Canyon frame ``(s, e, h)`` -> world ``(3,)`` (m)."""
        c, nrm, fz = self.frame_at(s)
        return np.array([c[0] + e * nrm[0], c[1] + e * nrm[1], fz + h])

    def project(self, x: float, y: float, hint: int = 0) -> tuple[float, float, int]:
        """World xy -> ``(s, e, segment)``, walking from segment ``hint``.

        Continuity from one control step to the next keeps this a couple of Python float
        operations instead of a search over the whole centerline.
        """
        c, tng, n_seg = self.center, self.tangent, self.s.size - 1
        i = min(max(hint, 0), n_seg - 1)
        for _ in range(n_seg):
            u = (x - c[i, 0]) * tng[i, 0] + (y - c[i, 1]) * tng[i, 1]
            if u > _DS and i < n_seg - 1:
                i += 1
            elif u < 0.0 and i > 0:
                i -= 1
            else:
                break
        nx, ny = self.normal[i]
        e = (x - c[i, 0]) * nx + (y - c[i, 1]) * ny
        return float(self.s[i] + u), float(e), i

    def collision(self, s: float, e: float, h: float, radius: float,
                  first_obstacle: int = 0) -> str:
        """What a sphere of ``radius`` (m) at canyon-frame ``(s, e, h)`` touches, or ``""``.

        Returns one of ``"floor"``, ``"ceiling"`` (above the rim), ``"wall"``,
        ``"obstacle"``, ``"end"`` (the closed end of the canyon) or ``""``.
        Obstacles before index ``first_obstacle`` are not tested.
        """
        if h < radius:
            return "floor"
        d = self.depth_at(s)
        if h > d:
            return "ceiling"
        if abs(e) > self.half_width_at(s, h) - radius:
            return "wall"
        if s > self.s[-1] - radius:
            return "end"
        for ob in self.obstacles[first_obstacle:]:
            if ob.s_min - radius > s:
                break
            if ob.s_max + radius < s:
                continue
            for b in ob.boxes:
                if (b[0] - radius <= s <= b[1] + radius and b[2] - radius <= e <= b[3] + radius
                        and b[4] - radius <= h <= b[5] + radius):
                    return "obstacle"
        return ""

    def next_obstacle(self, s: float) -> int:
        """Index of the first obstacle not yet behind ``s`` (``len(obstacles)`` if none)."""
        for k, ob in enumerate(self.obstacles):
            if ob.s_max >= s:
                return k
        return len(self.obstacles)

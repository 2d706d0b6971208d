"""Procedural, seeded forests around a red chair: trees, seasons, start points, collisions.

Frame: RotorPy's world frame, east-north-up metres (``x`` east, ``y`` north, ``z`` up,
``z = 0`` the flat ground); yaw is counter-clockwise from ``+x``. The chair stands at the
origin.

A tree is a solid of revolution about a vertical axis, so every collision test is exact
and analytic for the drone's collision shape (a vertical cylinder, see
:meth:`ForestWorld.radius_in_band`):

- a trunk: a frustum from the ground to ``trunk_top``, radius ``trunk_radius`` at the
  ground tapering to ``TAPER * trunk_radius`` at the top;
- a broadleaf crown: a sphere of radius ``crown_radius`` around height ``crown_z``
  (absent in winter: the broadleaf trees stand leafless);
- a conifer crown: a cone from height ``crown_z`` (its base, radius ``crown_radius``) to
  its apex at ``crown_top`` (evergreen: present in every season).

The rendered meshes (:mod:`~guardian_policy.envs.forest.mesh`) are polygonal
approximations of the same solids.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

SEASONS = ("spring", "autumn", "winter")
BROADLEAF, CONIFER = 0, 1
TAPER = 0.6  # trunk top radius / base radius
N_STARTS = 4
START_BEARINGS_DEG = (0.0, 90.0, 180.0, 270.0)  # start k lies at this bearing from the chair


def evaluation_schedule(seed: int) -> dict[str, int | str]:
    """The start point and season that evaluations fly from world ``seed`` (``env.reset``
    options): the paper's four start points.

    ``start = seed % 4`` and ``season = SEASONS[(seed + seed // 4) % 3]``: any 4
    consecutive seeds fly the four start points once each, and any 12 consecutive seeds
    fly each (start, season) pair once. The paper's 8 flights per condition (seeds 0..7)
    fly every start twice, in spring/autumn/winter 3/2/3 times.
    """
    s = int(seed)
    return {"start": s % N_STARTS, "season": SEASONS[(s + s // N_STARTS) % len(SEASONS)]}


@dataclass(frozen=True)
class Palette:
    """Base colours (linear RGB in [0, 1]) and lighting of one season."""

    ground: tuple[float, float, float]
    trunk: tuple[float, float, float]
    broadleaf: tuple[tuple[float, float, float], ...]  # a tree draws one of these
    conifer: tuple[float, float, float]
    sky_horizon: tuple[float, float, float]
    sky_zenith: tuple[float, float, float]
    sun: float  # direct (Lambert) light intensity
    sky_light: float  # hemispherical sky light: ``sky_light * (1 + n_z) / 2``
    ambient: float  # uniform light


PALETTES: dict[str, Palette] = {
    "spring": Palette(
        ground=(0.30, 0.46, 0.16), trunk=(0.36, 0.27, 0.19),
        broadleaf=((0.36, 0.64, 0.18), (0.44, 0.70, 0.22), (0.28, 0.55, 0.15)),
        conifer=(0.12, 0.30, 0.14), sky_horizon=(0.80, 0.87, 0.96),
        sky_zenith=(0.36, 0.56, 0.90), sun=0.75, sky_light=0.25, ambient=0.12),
    "autumn": Palette(
        ground=(0.46, 0.31, 0.14), trunk=(0.33, 0.24, 0.17),
        broadleaf=((0.88, 0.46, 0.09), (0.80, 0.30, 0.07), (0.86, 0.66, 0.14),
                   (0.62, 0.22, 0.08)),
        conifer=(0.13, 0.28, 0.13), sky_horizon=(0.84, 0.84, 0.86),
        sky_zenith=(0.52, 0.62, 0.80), sun=0.65, sky_light=0.28, ambient=0.12),
    "winter": Palette(
        ground=(0.92, 0.93, 0.96), trunk=(0.24, 0.20, 0.17),
        broadleaf=((0.0, 0.0, 0.0),),  # unused: leafless
        conifer=(0.17, 0.27, 0.21), sky_horizon=(0.86, 0.88, 0.91),
        sky_zenith=(0.62, 0.68, 0.78), sun=0.55, sky_light=0.35, ambient=0.15),
}

CHAIR_COLOR = (0.86, 0.04, 0.03)
CHAIR_FRAME_COLOR = (0.12, 0.12, 0.13)
#: the chair's reference point (m): the center of its seat, what "distance to the chair" uses
CHAIR_CENTER_Z = 0.45


@dataclass(frozen=True)
class ForestParams:
    """Layout of the generated forests (lengths in metres).

    Attributes:
        half_size: trees are planted on the square ``[-half_size, half_size]^2``.
        cell: jittered-grid spacing: each cell of this size holds at most one tree
            (anywhere in the cell; the grid is offset per seed).
        occupancy: probability that a cell holds a tree (density about occupancy / cell^2).
        min_spacing: trunk axes are at least this far apart.
        start_distance: range of the start points' distance from the chair.
        clearance: no tree part below ``clear_height`` comes closer than this to a
            start point or to the chair (horizontal distance to its surface).
        clear_height: see ``clearance``.
        conifer_fraction: range of the per-seed fraction of conifers.
    """

    half_size: float = 70.0
    cell: float = 5.0
    occupancy: float = 0.8
    min_spacing: float = 1.5
    start_distance: tuple[float, float] = (25.0, 40.0)
    clearance: float = 3.0
    clear_height: float = 4.0
    conifer_fraction: tuple[float, float] = (0.2, 0.45)


@dataclass
class ForestWorld:
    """A generated forest. Build with :meth:`generate`; tree arrays are ``(N,)``.

    Attributes:
        seed, season: what generated it.
        params: its :class:`ForestParams`.
        tree_xy: ``(N, 2)`` trunk axis positions (m).
        kind: ``(N,)`` ``BROADLEAF`` (0) or ``CONIFER`` (1).
        trunk_radius, trunk_top: trunk base radius and height (m).
        crown_radius, crown_z, crown_top: see the module docstring; ``has_crown`` is
            False for leafless broadleaf trees (winter).
        tree_color: ``(N, 3)`` crown base colour.
        chair_yaw: the chair's facing (rad).
        sun_azimuth, sun_elevation: direction towards the sun (rad; azimuth
            counter-clockwise from +x).
        starts: ``(4, 3)`` start positions (m) at bearings 0, 90, 180, 270 degrees.
        palette: the season's :class:`Palette`.
    """

    seed: int
    season: str
    params: ForestParams
    tree_xy: np.ndarray
    kind: np.ndarray
    trunk_radius: np.ndarray
    trunk_top: np.ndarray
    crown_radius: np.ndarray
    crown_z: np.ndarray
    crown_top: np.ndarray
    has_crown: np.ndarray
    tree_color: np.ndarray
    chair_yaw: float
    starts: np.ndarray
    palette: Palette
    sun_azimuth: float = 0.8
    sun_elevation: float = 0.8

    @property
    def chair_center(self) -> np.ndarray:
        """``(3,)`` world position of the chair's seat center (m)."""
        return np.array([0.0, 0.0, CHAIR_CENTER_Z])

    @property
    def num_trees(self) -> int:
        return len(self.tree_xy)

    # ------------------------------------------------------------------ generation
    @classmethod
    def generate(cls, seed: int, season: str | None = None, start_height: float = 1.8,
                 params: ForestParams | None = None) -> ForestWorld:
        """The forest of ``seed`` (same arguments -> same world).

        The layout (trees, start points) depends on the seed only; ``season`` (default:
        drawn from the seed) changes colours and removes the broadleaf crowns in winter,
        so one seed gives the same forest in every season.

        Args:
            seed: non-negative integer.
            season: one of :data:`SEASONS`, or None to draw it from the seed.
            start_height: height of the start points above the ground (m).
            params: layout parameters.
        """
        if season is not None and season not in SEASONS:
            raise ValueError(f"season must be one of {SEASONS} or None. Got {season!r}.")
        if not (math.isfinite(start_height) and start_height > 0):
            raise ValueError(f"start_height must be a positive number. Got {start_height}.")
        p = params or ForestParams()
        layout_ss, _, color_ss = np.random.SeedSequence([int(seed), 0xF0E57]).spawn(3)
        rng = np.random.default_rng(layout_ss)
        if season is None:
            season = cls.season_of(seed)
        pal = PALETTES[season]

        # Start points, then trees on a jittered grid.
        dist = rng.uniform(*p.start_distance, size=N_STARTS)
        bearing = np.radians(START_BEARINGS_DEG)
        starts = np.stack([dist * np.cos(bearing), dist * np.sin(bearing),
                           np.full(N_STARTS, float(start_height))], axis=1)
        # Grid offset drawn per seed and full jitter: no lines stay free by construction.
        n_side = int(round(2 * p.half_size / p.cell))
        g = (np.arange(n_side) + 0.5) * p.cell - p.half_size
        gx, gy = np.meshgrid(g, g, indexing="ij")
        n = gx.size
        offset = rng.uniform(-0.5 * p.cell, 0.5 * p.cell, size=2)
        jitter = rng.uniform(-0.5 * p.cell, 0.5 * p.cell, size=(n, 2))
        xy = np.clip(np.stack([gx.ravel(), gy.ravel()], axis=1) + offset + jitter,
                     -p.half_size, p.half_size)
        keep = rng.uniform(size=n) < p.occupancy
        # Trunks at least min_spacing apart (of two too close, the later cell goes).
        pairs = cKDTree(xy).query_pairs(p.min_spacing, output_type="ndarray")
        for i, j in pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]:
            if keep[i] and keep[j]:
                keep[j] = False
        kind = (rng.uniform(size=n) < rng.uniform(*p.conifer_fraction)).astype(np.int8)
        # Shapes (drawn for every cell, so the draws do not depend on which are kept).
        r_b = rng.uniform(0.12, 0.30, n)
        r_c = rng.uniform(0.10, 0.22, n)
        crown_r_b = rng.uniform(2.0, 3.4, n)
        crown_z_b = np.maximum(rng.uniform(5.5, 9.0, n), crown_r_b + 3.0)
        crown_r_c = rng.uniform(1.1, 2.1, n)
        crown_z_c = rng.uniform(0.6, 2.6, n)
        crown_top_c = rng.uniform(8.0, 15.0, n)
        con = kind == CONIFER
        trunk_radius = np.where(con, r_c, r_b)
        crown_radius = np.where(con, crown_r_c, crown_r_b)
        crown_z = np.where(con, crown_z_c, crown_z_b)
        crown_top = np.where(con, crown_top_c, crown_z_b + crown_r_b)
        trunk_top = np.where(con, crown_z_c + 0.35 * (crown_top_c - crown_z_c),
                             crown_z_b + 0.3 * crown_r_b)
        crng = np.random.default_rng(color_ss)
        choice = crng.integers(len(pal.broadleaf), size=n)
        shade = crng.uniform(0.85, 1.15, size=(n, 1))
        color = np.where(con[:, None], np.asarray(pal.conifer)[None],
                         np.asarray(pal.broadleaf)[choice]) * shade
        has_crown = con | (season != "winter")
        sun_az, sun_el = crng.uniform(-math.pi, math.pi), math.radians(crng.uniform(35.0, 60.0))

        world = cls(int(seed), season, p, xy, kind, trunk_radius, trunk_top, crown_radius,
                    crown_z, crown_top, has_crown, np.clip(color, 0.0, 1.0),
                    float(rng.uniform(-math.pi, math.pi)), starts, pal, float(sun_az),
                    float(sun_el))
        # Clearance around the starts and the chair (measured with every crown present,
        # so that the same trees are removed in every season).
        full = world._subset(np.ones(n, dtype=bool))
        full.has_crown = np.ones(n, dtype=bool)
        extent = full.radius_in_band(0.0, p.clear_height)
        for c in np.concatenate([starts[:, :2], [[0.0, 0.0]]]):
            keep &= np.hypot(xy[:, 0] - c[0], xy[:, 1] - c[1]) - extent >= p.clearance
        return world._subset(keep)

    @staticmethod
    def season_of(seed: int) -> str:
        """The season :meth:`generate` draws for ``seed`` when none is given."""
        season_ss = np.random.SeedSequence([int(seed), 0xF0E57]).spawn(3)[1]
        return SEASONS[int(np.random.default_rng(season_ss).integers(len(SEASONS)))]

    def _subset(self, mask: np.ndarray) -> ForestWorld:
        arrays = {k: getattr(self, k)[mask] for k in (
            "tree_xy", "kind", "trunk_radius", "trunk_top", "crown_radius", "crown_z",
            "crown_top", "has_crown", "tree_color")}
        return ForestWorld(self.seed, self.season, self.params, chair_yaw=self.chair_yaw,
                           starts=self.starts, palette=self.palette,
                           sun_azimuth=self.sun_azimuth, sun_elevation=self.sun_elevation,
                           **arrays)

    # ------------------------------------------------------------------ queries
    def radius_in_band(self, z_lo: float, z_hi: float, idx: np.ndarray | None = None,
                       parts: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Largest horizontal extent (m) of each tree within heights ``[z_lo, z_hi]``.

        A vertical cylinder of radius ``r`` spanning ``[z_lo, z_hi]`` whose axis is at
        horizontal distance ``d`` from a tree's axis touches the tree iff
        ``d < r + radius_in_band(z_lo, z_hi)``: exact, since every part is a solid of
        revolution about that axis. 0 where the band misses the tree.

        Args:
            z_lo, z_hi: the band (m), ``z_lo <= z_hi``.
            idx: indices of the trees to evaluate (default all).
            parts: also return the crowns' share: ``(total, crown)``.

        Returns:
            ``(n,)`` float64, or ``(total, crown)`` with ``parts=True``.
        """
        sl = slice(None) if idx is None else idx
        r0, ht = self.trunk_radius[sl], self.trunk_top[sl]
        zl = max(z_lo, 0.0)
        trunk = np.where((z_hi >= 0.0) & (zl <= ht), r0 * (1.0 - (1.0 - TAPER) * zl / ht), 0.0)
        cr, cz, ctop = self.crown_radius[sl], self.crown_z[sl], self.crown_top[sl]
        con = self.kind[sl] == CONIFER
        # cone: radius cr at its base cz, 0 at ctop (decreasing with height)
        zc = np.maximum(z_lo, cz)
        cone = np.where((z_hi >= cz) & (z_lo <= ctop), cr * (ctop - zc) / (ctop - cz), 0.0)
        # sphere: full radius when the band contains its center, else the nearer end
        dz = np.where((z_lo <= cz) & (cz <= z_hi), 0.0,
                      np.minimum(abs(z_lo - cz), abs(z_hi - cz)))
        sphere = np.sqrt(np.maximum(cr * cr - dz * dz, 0.0))
        crown = np.where(self.has_crown[sl], np.where(con, cone, sphere), 0.0)
        total = np.maximum(trunk, crown)
        return (total, crown) if parts else total

    def near(self, xy: np.ndarray, radius: float) -> np.ndarray:
        """Indices of the trees whose axis is within ``radius`` (m) of ``xy`` ``(2,)``."""
        d2 = ((self.tree_xy - xy) ** 2).sum(axis=1)
        return np.flatnonzero(d2 <= radius * radius)

    def collision(self, position: np.ndarray, radius: float, half_height: float,
                  candidates: np.ndarray | None = None) -> str:
        """What a vertical cylinder (``radius``, ``half_height``, m) centred at ``position``
        touches: ``"ground"``, ``"trunk"``, ``"crown"`` or ``""`` (nothing).

        Args:
            candidates: indices of the trees to test (default all); trees farther than
                their largest extent plus ``radius`` can be left out.
        """
        x, y, z = float(position[0]), float(position[1]), float(position[2])
        if z - half_height <= 0.0:
            return "ground"
        idx = np.arange(self.num_trees) if candidates is None else candidates
        if len(idx) == 0:
            return ""
        d = np.hypot(self.tree_xy[idx, 0] - x, self.tree_xy[idx, 1] - y)
        total, crown = self.radius_in_band(z - half_height, z + half_height, idx, parts=True)
        hit = d < total + radius
        if not hit.any():
            return ""
        # The part touched: a crown when the crown alone is touched.
        return "crown" if (d < crown + radius)[hit].any() else "trunk"

    def max_extent(self) -> np.ndarray:
        """``(N,)`` largest horizontal extent of each tree at any height (m)."""
        return np.maximum(self.trunk_radius, np.where(self.has_crown, self.crown_radius, 0.0))

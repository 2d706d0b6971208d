"""Triangle meshes of a :class:`~guardian_policy.envs.forest.world.ForestWorld`.

Everything is one triangle soup with per-face base colours, so one Embree query and one
gather per frame colour the image (see :mod:`~guardian_policy.envs.forest.camera`):

- ground: 2 m tiles over the forest (each tile's colour jittered a few percent, which
  gives the ground a texture the camera can see move) and a flat skirt beyond;
- trunks: 10-sided frustums with a top cap;
- broadleaf crowns: icospheres (80 faces); conifer crowns: 14-sided cones with a base
  cap; crown faces are jittered in brightness (foliage texture);
- the chair: a box-built camping chair (red seat, back and armrests on a dark frame).

Faces are wound so that their normals point out of each solid (the ground's up), which
the Lambert shading relies on. Vertices come from the same tree parameters the world's
collision test uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh

from guardian_policy.envs.forest.world import (
    CHAIR_COLOR,
    CHAIR_FRAME_COLOR,
    CONIFER,
    TAPER,
    ForestWorld,
)

GROUP_GROUND, GROUP_TRUNK, GROUP_CROWN, GROUP_CHAIR = 0, 1, 2, 3
TRUNK_SECTIONS, CONE_SECTIONS, SPHERE_SUBDIVISIONS = 10, 14, 1
TILE = 2.0  # ground tile size (m)
SKIRT = 400.0  # the flat ground reaches this far from the chair (m)


@dataclass
class SceneMesh:
    """One triangle soup with per-face attributes.

    Attributes:
        vertices: ``(V, 3)`` float64 (m); faces: ``(F, 3)`` int64.
        base_color: ``(F, 3)`` float64 linear RGB in [0, 1].
        group: ``(F,)`` int8, one of the ``GROUP_*`` codes.
    """

    vertices: np.ndarray
    faces: np.ndarray
    base_color: np.ndarray
    group: np.ndarray

    def trimesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices, self.faces, process=False)


def _orient(verts: np.ndarray, faces: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Flip the faces whose normal points towards their solid's ``inside`` point ``(F, 3)``."""
    tri = verts[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("ij,ij->i", n, tri.mean(axis=1) - inside) < 0
    faces = faces.copy()
    faces[flip] = faces[flip][:, ::-1]
    return faces


def _rings(centers: np.ndarray, z: np.ndarray, radius: np.ndarray, sections: int
           ) -> np.ndarray:
    """``(N, sections, 3)`` horizontal circles of ``radius`` at height ``z``."""
    a = 2 * np.pi * np.arange(sections) / sections
    ring = np.stack([np.cos(a), np.sin(a)], axis=1)  # (S, 2)
    xy = centers[:, None, :] + radius[:, None, None] * ring[None]
    return np.concatenate([xy, np.broadcast_to(z[:, None, None], xy.shape[:2] + (1,))], axis=2)


def _band_faces(sections: int) -> np.ndarray:
    """Faces joining ring 0 (indices 0..S-1) and ring 1 (S..2S-1) of one solid."""
    i = np.arange(sections)
    j = (i + 1) % sections
    return np.concatenate([np.stack([i, j, i + sections], 1),
                           np.stack([j, j + sections, i + sections], 1)])


def _fan_faces(first: int, sections: int) -> np.ndarray:
    i = np.arange(1, sections - 1)
    return np.stack([np.full_like(i, first), first + i, first + i + 1], axis=1)


def _stack(parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]], offset: int
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Concatenate ``(verts (N, v, 3), faces (f, 3), inside (N, 3))`` per-solid templates."""
    verts, faces, inside = [], [], []
    for v, f, c in parts:
        n, nv = v.shape[:2]
        base = offset + nv * np.arange(n)[:, None, None]
        verts.append(v.reshape(-1, 3))
        faces.append((f[None] + base).reshape(-1, 3))
        inside.append(np.repeat(c, len(f), axis=0))
        offset += n * nv
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(inside)


def _ground(world: ForestWorld, rng: np.random.Generator
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    h = world.params.half_size + 10.0
    n = int(math.ceil(2 * h / TILE))
    g = -h + TILE * np.arange(n + 1)
    gx, gy = np.meshgrid(g, g, indexing="ij")
    verts = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = (i * (n + 1) + j).ravel()
    b, c, d = a + n + 1, a + 1, a + n + 2
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([c, b, d], 1)])
    jitter = rng.uniform(0.9, 1.1, size=(n * n, 1)) * rng.uniform(0.97, 1.03, size=(n * n, 3))
    colors = np.clip(np.asarray(world.palette.ground) * np.tile(jitter, (2, 1)), 0.0, 1.0)
    # Skirt: four trapezoids from the tiled square out to SKIRT.
    k = len(verts)
    sq = np.array([[-h, -h], [h, -h], [h, h], [-h, h]], dtype=np.float64)
    verts = np.concatenate([verts, np.c_[sq, np.zeros(4)], np.c_[sq * (SKIRT / h), np.zeros(4)]])
    skirt = []
    for q in range(4):
        p0, p1 = k + q, k + (q + 1) % 4
        o0, o1 = p0 + 4, p1 + 4
        skirt += [[p0, o0, p1], [p1, o0, o1]]
    faces = np.concatenate([faces, np.array(skirt)])
    colors = np.concatenate([colors, np.tile(world.palette.ground, (8, 1))])
    # Normals up: orient against a point below the ground.
    faces = _orient(verts, faces, np.array([[0.0, 0.0, -1.0]]))
    return verts, faces, colors


def _box(center: np.ndarray, size: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``(8, 3)`` and faces ``(12, 3)`` of a box rotated by ``yaw`` about z."""
    s = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    c, sn = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return (s * size) @ rot.T + center, faces


def chair_boxes(yaw: float) -> list[tuple[np.ndarray, np.ndarray, tuple[float, float, float]]]:
    """The chair as ``(center, size, colour)`` boxes in world metres (chair at the origin;
    local x: forward, the way a sitter faces; y: left)."""
    red, frame = CHAIR_COLOR, CHAIR_FRAME_COLOR
    local = [
        ((0.0, 0.0, 0.45), (0.50, 0.56, 0.06), red),  # seat
        ((-0.27, 0.0, 0.78), (0.06, 0.56, 0.62), red),  # back
        ((0.0, 0.32, 0.66), (0.46, 0.08, 0.05), red),  # armrests
        ((0.0, -0.32, 0.66), (0.46, 0.08, 0.05), red),
    ]
    for x in (-0.24, 0.24):
        for y in (-0.30, 0.30):
            local.append(((x, y, 0.22), (0.035, 0.035, 0.44), frame))  # legs
    c, s = math.cos(yaw), math.sin(yaw)
    out = []
    for (x, y, z), size, col in local:
        out.append((np.array([c * x - s * y, s * x + c * y, z]), np.array(size), col))
    return out


def scene_mesh(world: ForestWorld) -> SceneMesh:
    """The world's ground, trees and chair as one :class:`SceneMesh`."""
    rng = np.random.default_rng(np.random.SeedSequence([world.seed, 0x3E54]))
    gv, gf, gc = _ground(world, rng)
    verts, faces, colors, groups = [gv], [gf], [gc], [np.full(len(gf), GROUP_GROUND)]
    offset = len(gv)
    xy, n = world.tree_xy, world.num_trees
    pal = world.palette

    def add(parts, color: np.ndarray, group: int) -> None:
        nonlocal offset
        v, f, inside = _stack(parts, offset)
        f = _orient(np.concatenate(verts + [v]), f, inside)
        verts.append(v)
        faces.append(f)
        colors.append(color)
        groups.append(np.full(len(f), group))
        offset += len(v)

    def foliage(idx: np.ndarray, faces_per_crown: int) -> np.ndarray:
        col = np.repeat(world.tree_color[idx], faces_per_crown, axis=0)
        return np.clip(col * rng.uniform(0.8, 1.12, size=(len(col), 1)), 0.0, 1.0)

    # Trunks: bottom ring slightly below ground, top ring, top cap.
    if n:
        S = TRUNK_SECTIONS
        v = np.concatenate([_rings(xy, np.full(n, -0.1), world.trunk_radius, S),
                            _rings(xy, world.trunk_top, TAPER * world.trunk_radius, S)], axis=1)
        f = np.concatenate([_band_faces(S), _fan_faces(S, S)])
        inside = np.c_[xy, 0.5 * world.trunk_top]
        trunk_col = np.asarray(pal.trunk) * rng.uniform(0.85, 1.15, size=(n, 1))
        add([(v, f, inside)], np.repeat(np.clip(trunk_col, 0, 1), len(f), axis=0), GROUP_TRUNK)

    crowned = world.has_crown
    con = np.flatnonzero(crowned & (world.kind == CONIFER))
    broad = np.flatnonzero(crowned & (world.kind != CONIFER))
    if len(con):
        S = CONE_SECTIONS
        base = _rings(xy[con], world.crown_z[con], world.crown_radius[con], S)
        apex = np.c_[xy[con], world.crown_top[con]][:, None, :]
        v = np.concatenate([base, apex], axis=1)  # (n, S + 1, 3)
        i = np.arange(S)
        f = np.concatenate([np.stack([i, (i + 1) % S, np.full(S, S)], 1), _fan_faces(0, S)])
        inside = np.c_[xy[con], world.crown_z[con] + 0.25 * (world.crown_top[con]
                                                              - world.crown_z[con])]
        add([(v, f, inside)], foliage(con, len(f)), GROUP_CROWN)
    if len(broad):
        ico = trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS)
        unit, f = np.asarray(ico.vertices), np.asarray(ico.faces)
        center = np.c_[xy[broad], world.crown_z[broad]]
        v = center[:, None, :] + world.crown_radius[broad][:, None, None] * unit[None]
        add([(v, f, center)], foliage(broad, len(f)), GROUP_CROWN)
    # Chair.
    parts_v, parts_f, parts_c = [], [], []
    for center, size, col in chair_boxes(world.chair_yaw):
        bv, bf = _box(center, size, world.chair_yaw)
        bf = _orient(bv, bf, np.repeat(center[None], len(bf), axis=0))
        parts_f.append(bf + offset + 8 * len(parts_v))
        parts_v.append(bv)
        parts_c.append(np.tile(col, (len(bf), 1)))
    verts.append(np.concatenate(parts_v))
    faces.append(np.concatenate(parts_f))
    colors.append(np.concatenate(parts_c))
    groups.append(np.full(sum(len(x) for x in parts_f), GROUP_CHAIR))
    return SceneMesh(np.concatenate(verts), np.concatenate(faces).astype(np.int64),
                     np.concatenate(colors).astype(np.float64),
                     np.concatenate(groups).astype(np.int8))

"""Triangle meshes of a :class:`~guardian_policy.envs.canyon.world.CanyonWorld`.

The terrain (floor, walls, rims, end caps) and the obstacles are two meshes, so that a
ray's geometry id tells which one it hit. Vertices come from the same samples the world's
collision test interpolates.
"""

from __future__ import annotations

import numpy as np
import trimesh

from guardian_policy.envs.canyon.world import _BURY, _LEVELS, _PLATEAU, CanyonWorld


def _strip_faces(n_sections: int, n_ring: int) -> np.ndarray:
    """Faces joining consecutive rings of ``n_ring`` vertices (an open polyline each)."""
    i = np.arange(n_sections - 1)[:, None] * n_ring
    j = np.arange(n_ring - 1)[None, :]
    a, b = i + j, i + j + 1
    c, d = a + n_ring, b + n_ring
    faces = np.stack([np.stack([a, c, b], -1), np.stack([b, c, d], -1)], axis=2)
    return faces.reshape(-1, 3)


def terrain_mesh(world: CanyonWorld) -> trimesh.Trimesh:
    """Floor, walls and rim plateaus as one mesh, closed at both ends of the canyon."""
    # One cross-section ring, left rim -> left wall top..floor -> right wall floor..top -> rim.
    hw = world.half_width  # (N, L)
    d = world.depth[:, None]
    e_left = np.concatenate([-(hw[:, -1:] + _PLATEAU), -hw[:, ::-1]], axis=1)
    h_left = np.concatenate([d, d * _LEVELS[None, ::-1]], axis=1)
    e_ring = np.concatenate([e_left, -e_left[:, ::-1]], axis=1)  # (N, R)
    h_ring = np.concatenate([h_left, h_left[:, ::-1]], axis=1)
    xy = world.center[:, None, :] + e_ring[..., None] * world.normal[:, None, :]
    z = world.floor[:, None] + h_ring
    verts = np.concatenate([xy, z[..., None]], axis=2).reshape(-1, 3)
    n, r = e_ring.shape
    faces = [_strip_faces(n, r)]
    # End caps: a rectangle over the whole cross-section at both ends.
    for k in (0, n - 1):
        c, nrm, fz = world.center[k], world.normal[k], world.floor[k]
        w = hw[k, -1] + _PLATEAU
        quad = np.array([[*(c - w * nrm), fz - _BURY], [*(c + w * nrm), fz - _BURY],
                         [*(c + w * nrm), fz + world.depth[k]],
                         [*(c - w * nrm), fz + world.depth[k]]])
        base = len(verts)
        verts = np.concatenate([verts, quad])
        faces.append(np.array([[base, base + 1, base + 2], [base, base + 2, base + 3]]))
    return trimesh.Trimesh(verts, np.concatenate(faces), process=False)


def _box_mesh(world: CanyonWorld, box: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s0, s1, e0, e1, h0, h1 = box
    corners = [world.to_world(s, e, h) for s in (s0, s1) for e in (e0, e1) for h in (h0, h1)]
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5],  # s0, s1 faces
                      [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],  # e0, e1 faces
                      [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])  # h0, h1 faces
    return np.asarray(corners), faces


def obstacle_mesh(world: CanyonWorld) -> trimesh.Trimesh | None:
    """All obstacle boxes as one mesh (``None`` when the world has no obstacles)."""
    verts, faces = [], []
    for ob in world.obstacles:
        for box in ob.boxes:
            v, f = _box_mesh(world, box)
            faces.append(f + sum(len(x) for x in verts))
            verts.append(v)
    if not verts:
        return None
    return trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=False)

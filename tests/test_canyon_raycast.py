"""Ray image against geometry built by hand: a wall, an obstacle and a waypoint."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from guardian_policy.envs.canyon.raycast import (
    EmbreeScene,
    RayCaster,
    body_ray_directions,
    body_to_world,
    foveation_unwarp,
    foveation_warp,
    project_to_image,
    supersampled_ray_directions,
)


def _wall(x: float) -> trimesh.Trimesh:
    """A 2 km x 2 km wall facing -x at ``x`` metres (world east)."""
    box = trimesh.creation.box((2.0, 2000.0, 2000.0))
    box.apply_translation((x + 1.0, 0.0, 0.0))
    return box


def test_center_ray_looks_along_the_nose():
    d = body_ray_directions(19, 33, 120.0, 60.0)
    assert d.shape == (19 * 33, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    np.testing.assert_allclose(d[9 * 33 + 16], [1.0, 0.0, 0.0], atol=1e-12)
    assert d[0, 2] < 0 and d[0, 1] < 0  # row 0 looks up, column 0 looks left


def test_body_to_world_heading_east_and_roll():
    rot = body_to_world(0.0, 0.0, math.pi / 2)  # heading east
    np.testing.assert_allclose(rot @ [1, 0, 0], [1, 0, 0], atol=1e-12)  # nose east
    np.testing.assert_allclose(rot @ [0, 1, 0], [0, -1, 0], atol=1e-12)  # right wing south
    np.testing.assert_allclose(rot @ [0, 0, 1], [0, 0, -1], atol=1e-12)  # body down = down
    rot = body_to_world(math.pi / 2, 0.0, 0.0)  # north, rolled right 90 deg
    np.testing.assert_allclose(rot @ [0, 1, 0], [0, 0, -1], atol=1e-12)  # right wing down


@pytest.mark.parametrize("distance", [100.0, 250.0, 600.0])
def test_wall_ahead_is_seen_at_the_right_distance(distance):
    caster = RayCaster(19, 33, 120.0, 60.0, max_range=800.0)
    caster.set_scene(EmbreeScene(_wall(distance), None))
    img = caster.image(np.zeros(3), body_to_world(0.0, 0.0, math.pi / 2), np.zeros((0, 3)), 10.0)
    assert img.shape == (3, 19, 33) and img.dtype == np.float32
    assert img[0, 9, 16] == pytest.approx(1.0 - distance / 800.0, abs=1e-4)
    # Off-axis rays hit the plane farther away: distance / cos(angle).
    d = body_ray_directions(19, 33, 120.0, 60.0)[9 * 33 + 20]
    assert img[0, 9, 20] == pytest.approx(1.0 - distance / d[0] / 800.0, abs=1e-4)
    assert img[1].sum() == 0 and img[2].sum() == 0


def test_nothing_in_range_reads_zero_and_obstacle_and_waypoint_masks():
    caster = RayCaster(19, 33, 120.0, 60.0, max_range=800.0)
    caster.set_scene(EmbreeScene(_wall(900.0), _wall(300.0).apply_translation((0, 0, 1040.0))))
    east = body_to_world(0.0, 0.0, math.pi / 2)
    img = caster.image(np.zeros(3), east, np.zeros((0, 3)), 10.0)
    assert img[0, 9, 16] == 0.0  # wall beyond max_range
    assert img[2].sum() > 0 and img[2, 0, 16] == 1.0  # obstacle above the nose
    assert img[0, 0, 16] > 0.0
    wp = np.array([[200.0, 0.0, 0.0]])
    img = caster.image(np.zeros(3), east, wp, 10.0)
    assert img[1, 9, 16] == 1.0
    assert img[0, 9, 16] == pytest.approx(1.0 - 190.0 / 800.0, abs=1e-4)  # sphere front
    # A waypoint behind the aircraft is not drawn.
    img = caster.image(np.zeros(3), east, -wp, 10.0)
    assert img[1].sum() == 0


@pytest.mark.parametrize("foveation", [0.0, 0.6])
@pytest.mark.parametrize("attitude", [(0.0, 0.0, math.pi / 2), (0.4, -0.15, 2.0),
                                      (-1.1, 0.3, -0.7)])
def test_point_on_a_ray_projects_to_that_pixel_center(attitude, foveation):
    rows, cols, fov = 19, 33, (120.0, 60.0)
    caster = RayCaster(rows, cols, *fov, max_range=5000.0, foveation=foveation)
    # A closed box around the aircraft, so every ray hits something.
    room = trimesh.creation.box((1500.0, 1300.0, 900.0))
    room.invert()
    caster.set_scene(EmbreeScene(room, None))
    pos = np.array([20.0, -35.0, 10.0])
    rot = body_to_world(*attitude)
    dirs = caster.dirs_body @ rot.T
    hit = caster.scene.cast(np.tile(pos, (len(dirs), 1)), dirs, 5000.0)
    assert (hit["geomID"] >= 0).all()
    pts = pos + hit["tfar"][:, None].astype(np.float64) * dirs
    kw = {"foveation": foveation}
    xy = project_to_image(pts, pos, *attitude, fov, rows, cols, **kw)
    r, c = np.divmod(np.arange(rows * cols), cols)
    np.testing.assert_allclose(xy[:, 0], (c + 0.5) / cols, atol=1e-5)
    np.testing.assert_allclose(xy[:, 1], (r + 0.5) / rows, atol=1e-5)
    # The few-points path (plain floats) agrees with the array path.
    np.testing.assert_allclose(project_to_image(pts[[0, 300, 626]], pos, *attitude, fov,
                                                rows, cols, **kw), xy[[0, 300, 626]], atol=1e-12)
    # Passing the rotation gives the same; behind and outside the view read NaN.
    np.testing.assert_array_equal(
        project_to_image(pts, pos, *attitude, fov, rows, cols, rotation=rot, **kw), xy)
    back = pos - 100.0 * rot[:, 0]
    side = pos + 100.0 * rot[:, 1]  # 90 deg right: outside a 120 deg view
    up = pos + 100.0 * (rot[:, 0] - 1.2 * rot[:, 2])  # 50 deg above the nose
    assert np.isnan(project_to_image(np.stack([back, side, up]), pos, *attitude, fov,
                                     rows, cols, **kw)).all()


@settings(max_examples=200, deadline=None)
@given(u=st.floats(-3.0, 3.0), k=st.floats(0.0, 0.95))
def test_foveation_unwarp_inverts_the_warp(u, k):
    w = foveation_warp(np.float64(u), k)
    assert foveation_unwarp(w, k) == pytest.approx(u, abs=1e-12)
    assert foveation_warp(np.float64(1.0), k) == pytest.approx(1.0) and foveation_warp(np.float64(0.0), k) == 0.0


@settings(max_examples=200, deadline=None)
@given(s=st.lists(st.floats(-50.0, 50.0), min_size=1, max_size=5), k=st.floats(0.0, 0.95))
def test_foveation_unwarp_is_the_same_for_floats_arrays_and_beside_nan(s, k):
    """Each value is solved as if alone, to the iteration's tolerance: in plain floats, in
    an array, and in an array that also holds a NaN (a point out of view), which stays NaN.
    The NaN does not change when the iteration stops: the others come out bit for bit as
    in the array without it (were it to hold the iteration, values that settle into a
    one-ulp cycle, as s = (4.146, -20.03, -7.731) at k = 0.82 do, would come out differently)."""
    # that example, which the code that let a NaN hold the iteration got wrong
    ex = np.array([4.14612202, -20.02881095, -7.73127788])
    np.testing.assert_array_equal(foveation_unwarp(np.array([*ex, math.nan]), 0.8200199762323922)[:-1],
                                  foveation_unwarp(ex, 0.8200199762323922))
    alone = np.array([foveation_unwarp(float(x), k) for x in s])
    array = foveation_unwarp(np.array(s), k)
    np.testing.assert_allclose(array, alone, rtol=1e-15, atol=1e-15)
    with_nan = foveation_unwarp(np.array([*s, math.nan]), k)
    np.testing.assert_allclose(with_nan[:-1], alone, rtol=1e-15, atol=1e-15)
    np.testing.assert_array_equal(with_nan[:-1], array)
    assert math.isnan(with_nan[-1]) and math.isnan(foveation_unwarp(math.nan, k))


def test_foveated_grid_is_finer_at_the_boresight_by_1_minus_k_and_coarser_at_the_edges():
    """Azimuth steps of the middle row: ``1 - k`` times the even grid's at the boresight
    (to second order in the step), ``1 + 2 k`` at the edges; the field of view is kept."""
    rows, cols, k = 19, 201, 0.6
    even = body_ray_directions(rows, cols, 120.0, 60.0)
    fov = body_ray_directions(rows, cols, 120.0, 60.0, foveation=k)
    az = [np.degrees(np.arctan2(d[9 * cols:10 * cols, 1], d[9 * cols:10 * cols, 0])) for d in (even, fov)]
    np.testing.assert_allclose(np.diff(az[0]), 0.6, atol=1e-9)
    step = np.diff(az[1])
    assert step[cols // 2] == pytest.approx((1 - k) * 0.6, rel=1e-3)
    assert step[0] == pytest.approx((1 + 2 * k) * 0.6, rel=1e-2)
    assert az[1][0] == pytest.approx(-60.0) and az[1][-1] == pytest.approx(60.0)
    assert (np.diff(step[cols // 2:]) > 0).all()  # ever coarser towards the edge
    np.testing.assert_allclose(np.linalg.norm(fov, axis=1), 1.0, atol=1e-12)
    with pytest.raises(ValueError, match=r"foveation must be a number in \[0, 1\)\. Got 1\.0"):
        RayCaster(foveation=1.0)


def _brute_force_image(caster: RayCaster, terrain: trimesh.Trimesh, obstacle: trimesh.Trimesh,
                       pos: np.ndarray, rot: np.ndarray, waypoints: np.ndarray,
                       radius: float) -> np.ndarray:
    """The module docstring's image, ray by ray and sphere by sphere, in float64 with a
    Moller-Trumbore triangle test (no Embree) and no culling."""
    rays = _brute_force_rays(caster.dirs_body @ rot.T, caster.max_range, terrain, obstacle,
                             pos, waypoints, radius)
    return rays.reshape(3, caster.rows, caster.cols)


def _brute_force_rays(dirs: np.ndarray, max_range: float, terrain: trimesh.Trimesh,
                      obstacle: trimesh.Trimesh, pos: np.ndarray, waypoints: np.ndarray,
                      radius: float) -> np.ndarray:
    """(3, n): depth, waypoint and obstacle channels of each ray of ``dirs`` (n, 3) world."""
    max_range = float(max_range)
    n = len(dirs)
    t_mesh = np.full(n, np.inf)
    obstacle_first = np.zeros(n, bool)
    for k, mesh in enumerate((terrain, obstacle)):
        for a, b, c in mesh.vertices[mesh.faces]:
            e1, e2 = b - a, c - a
            pvec = np.cross(dirs, e2)
            det = pvec @ e1
            with np.errstate(all="ignore"):  # parallel rays: det = 0, masked below
                inv = 1.0 / det
                u = ((pos - a) @ pvec.T) * inv
                qvec = np.cross(pos - a, e1)
                v = (dirs @ qvec) * inv
                t = (e2 @ qvec) * inv
            hit = (np.abs(det) > 1e-12) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
            nearer = hit & (t < t_mesh)
            t_mesh[nearer], obstacle_first[nearer] = t[nearer], k == 1
    t_wp = np.full(n, np.inf)
    for i, d in enumerate(dirs):
        for c in waypoints:
            oc = c - pos
            b = d @ oc
            disc = b * b - (oc @ oc - radius * radius)
            if disc >= 0 and b - math.sqrt(disc) > 0:
                t_wp[i] = min(t_wp[i], b - math.sqrt(disc))
    t_mesh[t_mesh >= max_range] = np.inf
    t_wp[t_wp >= max_range] = np.inf
    t = np.minimum(t_mesh, t_wp)
    return np.stack([np.where(t < max_range, 1.0 - t / max_range, 0.0),
                     t_wp < t_mesh, obstacle_first & (t_mesh <= t_wp)])


@settings(max_examples=15, deadline=None)
@given(st.floats(-0.6, 0.6), st.floats(-0.3, 0.3), st.floats(1.2, 1.9),
       st.lists(st.tuples(st.floats(30.0, 700.0), st.floats(-300.0, 300.0),
                          st.floats(-150.0, 150.0)), max_size=5))
def test_image_equals_a_ray_by_ray_reference(roll, pitch, heading, wps):
    """The culled, float32 fast path against the brute force: waypoints anywhere (behind,
    overlapping, beyond range, in front of or behind the wall and the obstacle)."""
    terrain = _wall(500.0)
    obstacle = trimesh.creation.box((20.0, 80.0, 60.0))
    obstacle.apply_translation((250.0, 30.0, 0.0))
    caster = RayCaster(7, 11, 120.0, 60.0, max_range=800.0)
    caster.set_scene(EmbreeScene(terrain, obstacle))
    pos, rot = np.array([0.0, 5.0, -3.0]), body_to_world(roll, pitch, heading)
    waypoints = np.array(wps, dtype=np.float64).reshape(-1, 3)
    img = caster.image(pos, rot, waypoints, 25.0)
    ref = _brute_force_image(caster, terrain, obstacle, pos, rot, waypoints, 25.0)
    np.testing.assert_array_equal(img[1:], ref[1:])
    np.testing.assert_allclose(img[0], ref[0], atol=2e-5)


@settings(max_examples=8, deadline=None)
@given(st.floats(-0.6, 0.6), st.floats(-0.3, 0.3), st.floats(1.2, 1.9), st.integers(2, 3),
       st.lists(st.tuples(st.floats(30.0, 700.0), st.floats(-300.0, 300.0),
                          st.floats(-150.0, 150.0)), max_size=3))
def test_supersampled_image_reduces_a_ray_by_ray_reference(roll, pitch, heading, k, wps):
    """Each pixel: the nearest return of its k x k rays and the shares hitting a waypoint or
    the obstacle, against the brute force on the same rays."""
    terrain = _wall(500.0)
    obstacle = trimesh.creation.box((20.0, 80.0, 60.0))
    obstacle.apply_translation((250.0, 30.0, 0.0))
    caster = RayCaster(5, 7, 120.0, 60.0, max_range=800.0, supersample=k)
    caster.set_scene(EmbreeScene(terrain, obstacle))
    pos, rot = np.array([0.0, 5.0, -3.0]), body_to_world(roll, pitch, heading)
    waypoints = np.array(wps, dtype=np.float64).reshape(-1, 3)
    img = caster.image(pos, rot, waypoints, 25.0)
    rays = _brute_force_rays(supersampled_ray_directions(5, 7, 120.0, 60.0, k) @ rot.T, 800.0,
                             terrain, obstacle, pos, waypoints, 25.0).reshape(3, 35, k * k)
    np.testing.assert_allclose(img[0].ravel(), rays[0].max(axis=1), atol=2e-5)
    np.testing.assert_allclose(img[1:].reshape(2, -1), rays[1:].mean(axis=2), atol=1e-6)


def test_supersampled_rays_tile_each_pixel_and_see_a_thin_pillar_single_rays_miss():
    rows, cols, fov = 19, 33, (120.0, 60.0)
    single = body_ray_directions(rows, cols, *fov)
    np.testing.assert_array_equal(supersampled_ray_directions(rows, cols, *fov, 1), single)
    sub = supersampled_ray_directions(rows, cols, *fov, 4).reshape(rows * cols, 16, 3)
    az = np.degrees(np.arctan2(sub[..., 1], sub[..., 0]))  # (pixels, 16)
    spacing = fov[0] / (cols - 1)
    center_az = np.degrees(np.arctan2(single[:, 1], single[:, 0]))
    # the 4 azimuths of a pixel sit at -3/8, -1/8, 1/8, 3/8 of a spacing around its ray
    np.testing.assert_allclose(np.sort(np.unique(np.round(az[rows // 2 * cols + cols // 2], 9))),
                               np.array([-0.375, -0.125, 0.125, 0.375]) * spacing, atol=1e-9)
    np.testing.assert_allclose(az.mean(axis=1), center_az, atol=1e-9)
    # A 20 m wide full-height pillar 600 m ahead, centered between two ray columns
    # (1.9 deg wide against the 3.75 deg spacing): the single rays pass beside it.
    half_gap = math.radians(spacing / 2)
    pillar = trimesh.creation.box((20.0, 20.0, 2000.0))
    pillar.apply_translation((600.0 * math.cos(half_gap), -600.0 * math.sin(half_gap), 0.0))
    pos, rot = np.zeros(3), body_to_world(0.0, 0.0, math.pi / 2)  # heading east: body x = +x
    point, sampled = (RayCaster(rows, cols, *fov, supersample=s) for s in (1, 4))
    for c in (point, sampled):
        c.set_scene(EmbreeScene(_wall(5000.0), pillar))
    assert point.image(pos, rot, np.zeros((0, 3)), 20.0)[2].max() == 0.0
    cover = sampled.image(pos, rot, np.zeros((0, 3)), 20.0)[2]
    # (world -y is the body's right) it shows in the two pixels beside the gap right of
    # the nose, in each on the one sub-column of 4 nearest the gap
    mid = cover[rows // 2]
    assert set(np.flatnonzero(mid)) == {cols // 2, cols // 2 + 1}
    np.testing.assert_allclose(mid[cols // 2: cols // 2 + 2], [0.25, 0.25], atol=1e-6)

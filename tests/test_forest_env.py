"""ForestTarget-v0: spaces, check_env, determinism, seasons, camera, crashes, success, info."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import guardian_policy.envs  # noqa: F401  (registers the ids)
from guardian_policy.envs import FOREST_TARGET_ID, register_envs
from guardian_policy.envs.forest.camera import Camera, Lighting, camera_rotation
from guardian_policy.envs.forest.forest_target import (
    CRASH_REWARD,
    PROGRESS_REWARD,
    STATE_KEYS,
    SUCCESS_REWARD,
    ForestTargetEnv,
)
from guardian_policy.envs.forest.mesh import GROUP_GROUND, SceneMesh
from guardian_policy.envs.forest.world import BROADLEAF, ForestWorld

SMALL = {"resolution": (36, 64)}


def _fly(env: gym.Env, actions: np.ndarray, seed: int, options=None) -> tuple[list, list]:
    obs, info = env.reset(seed=seed, options=options)
    traj, imgs = [info["position"]], [obs["image"]]
    for a in actions:
        obs, _, term, trunc, info = env.step(a)
        traj.append(info["position"])
        imgs.append(obs["image"])
        if term or trunc:
            break
    return traj, imgs


def test_registration_spaces_and_info():
    register_envs()
    register_envs()
    env = gym.make(FOREST_TARGET_ID)
    assert env.observation_space["image"].shape == (3, 72, 128)  # what forest_cfc reads
    assert env.observation_space["image"].dtype == np.float32
    assert env.observation_space["state"].shape == (len(STATE_KEYS),)
    assert env.action_space.shape == (4,)
    assert env.unwrapped.dt == pytest.approx(0.1)
    fov_h, fov_v = env.unwrapped.fov_deg
    assert fov_h == 90.0 and fov_v == pytest.approx(2 * math.degrees(math.atan(72 / 128)))
    small = gym.make(FOREST_TARGET_ID, resolution=(36, 64))
    assert small.observation_space["image"].shape == (3, 36, 64)
    obs, info = small.reset(seed=0)
    assert small.observation_space.contains(obs)
    for key in ("position", "velocity", "attitude", "target_position", "distance_to_target",
                "max_deviation", "max_speed", "success", "crash", "crash_cause", "obstacles",
                "gaze_targets", "season", "start_index"):
        assert key in info
    assert set(info["gaze_targets"]) == {"waypoint", "threat", "path"}
    # Start point: 25-40 m from the chair, facing it, at bearing 90 * k degrees.
    k = info["start_index"]
    p = info["start_position"]
    assert 25.0 <= info["distance_to_target"] <= 40.0
    assert math.degrees(math.atan2(p[1], p[0])) % 360 == pytest.approx(90.0 * k, abs=1e-6)
    assert obs["state"][8] == pytest.approx(0.0, abs=1e-6)  # yaw to target
    env.close()
    small.close()


def test_check_env():
    check_env(ForestTargetEnv(**SMALL), skip_render_check=True)


def test_same_seed_same_actions_bit_identical_even_after_other_episodes():
    rng = np.random.default_rng(0)
    actions = np.clip(rng.normal(0.2, 0.4, (15, 4)), -1, 1).astype(np.float32)
    a, b = ForestTargetEnv(**SMALL), ForestTargetEnv(**SMALL)
    _fly(b, actions[:5], seed=5)  # b has flown another forest first
    ta, ia = _fly(a, actions, seed=3, options={"start": 2})
    tb, ib = _fly(b, actions, seed=3, options={"start": 2})
    assert len(ta) == len(tb) > 5
    assert all(np.array_equal(x, y) for x, y in zip(ta, tb, strict=True))
    assert all(np.array_equal(x, y) for x, y in zip(ia, ib, strict=True))
    trees_3 = a.world.tree_xy.copy()
    a.reset(seed=4)
    assert not np.array_equal(trees_3, a.world.tree_xy)
    # The start index is a function of the seed.
    assert a.reset(seed=11)[1]["start_index"] == b.reset(seed=11)[1]["start_index"]


def test_palettes_differ_by_season():
    env = ForestTargetEnv(resolution=(72, 128))
    means, ground = {}, {}
    for season in ("spring", "autumn", "winter"):
        obs, info = env.reset(seed=7, options={"start": 0, "season": season})
        assert info["season"] == season
        img = obs["image"]
        means[season] = img.mean(axis=(1, 2))  # (3,) RGB
        ground[season] = img[:, -12:].mean()  # bottom rows: ground
    r_s, g_s, _ = means["spring"]
    r_a, g_a, _ = means["autumn"]
    assert g_s > r_s  # spring is green
    assert r_a > g_a  # autumn is orange-red
    assert r_a / g_a > r_s / g_s
    assert ground["winter"] > ground["spring"] + 0.3 and ground["winter"] > ground["autumn"] + 0.3
    assert means["winter"].mean() > max(means["spring"].mean(), means["autumn"].mean())
    # The same forest in every season: winter removes the broadleaf crowns only.
    w_s = ForestWorld.generate(7, "spring")
    w_w = ForestWorld.generate(7, "winter")
    assert np.array_equal(w_s.tree_xy, w_w.tree_xy)
    assert not w_w.has_crown[w_w.kind == BROADLEAF].any()


def test_chair_is_red_in_the_image_when_in_view():
    env = ForestTargetEnv(resolution=(72, 128))
    for season in ("spring", "autumn", "winter"):
        # 2.8 m from the chair (inside the tree clearance), facing it.
        obs, info = env.reset(seed=2, options={"season": season,
                                               "position": [2.8, 0.0, 1.2]})
        xy = info["gaze_targets"]["waypoint"]
        assert np.isfinite(xy).all()
        cam = env.unwrapped.camera
        want = cam.project(info["target_position"][None], info["position"],
                           camera_rotation(info["attitude"][2], math.radians(10.0)))[0]
        np.testing.assert_allclose(xy, want)
        c, r = int(xy[0] * 128), int(xy[1] * 72)
        red, green, blue = obs["image"][:, r, c]
        assert red > 0.4 and red > 2.5 * green and red > 2.5 * blue, (season, red, green, blue)


def test_lambert_shading_of_a_single_plane_matches_hand_computation():
    # A tilted ground-like plane 2 m below the camera: plane below the horizon, sky above.
    n = np.array([-0.3, 0.2, 1.0]) / np.linalg.norm([-0.3, 0.2, 1.0])
    t1 = np.cross(n, [1.0, 0.0, 0.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    p0 = np.array([0.0, 0.0, -2.0])
    big = 2000.0
    verts = np.array([p0 + big * (s1 * t1 + s2 * t2) for s1, s2 in
                      ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    tri = verts[faces]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    faces[(nrm @ n) < 0] = faces[(nrm @ n) < 0][:, ::-1]  # wind for normal n
    base = np.array([0.6, 0.4, 0.2])
    mesh = SceneMesh(verts, faces, np.tile(base, (2, 1)), np.full(2, GROUP_GROUND))
    sun = np.array([-0.5, 0.3, 0.8]) / np.linalg.norm([-0.5, 0.3, 0.8])
    light = Lighting(tuple(sun), sun=0.7, sky_light=0.3, ambient=0.1,
                     sky_horizon=(0.8, 0.85, 0.9), sky_zenith=(0.3, 0.5, 0.9),
                     fog_distance=50.0)
    cam = Camera(24, 40, fov_h_deg=90.0)
    cam.set_scene(mesh, light)
    rot = camera_rotation(0.0, 0.0)
    img = cam.render(np.zeros(3), rot)
    # By hand: every ray d of pixel (r, c) hits the plane at t = (p0 . n) / (d . n).
    k = light.ambient + light.sky_light * 0.5 * (1 + n[2]) + light.sun * max(n @ sun, 0.0)
    lit = base * k
    d = cam.dirs_cam @ rot.T
    t = (p0 @ n) / (d @ n)
    up = np.clip(d[:, 2], 0, 1) ** 0.6
    sky = (np.asarray(light.sky_horizon)[None] + (np.asarray(light.sky_zenith)
                                                   - np.asarray(light.sky_horizon))[None]
           * up[:, None])
    w = np.exp(-t / light.fog_distance)
    hit = (t > 0) & (t < cam.far)
    assert hit.sum() > 0.3 * len(t) and (~hit).sum() > 0  # both plane and sky in view
    want = np.where(hit[:, None], sky + (lit[None] - sky) * w[:, None], sky)
    got = img.reshape(3, -1).T
    edge = np.abs(t - cam.far) < 2.0  # float32 ray length at the far limit
    np.testing.assert_allclose(got[~edge], want[~edge], atol=2e-4)
    # Pixel rays: row 0 looks up, column 0 left (camera y is left).
    assert d.reshape(24, 40, 3)[0, 0, 2] > 0 and d.reshape(24, 40, 3)[0, 0, 1] > 0


def _trunk_run(world: ForestWorld, run: float = 5.0) -> tuple[int, np.ndarray, float]:
    """A broadleaf tree and a start ``run`` m from its trunk with nothing else in between."""
    r_band = world.radius_in_band(1.5, 2.1) + 0.3
    for i in np.flatnonzero(world.kind == BROADLEAF):
        for ang in np.linspace(0, 2 * np.pi, 16, endpoint=False):
            u = np.array([math.cos(ang), math.sin(ang)])
            start = world.tree_xy[i] + (run + world.trunk_radius[i]) * u
            rel = world.tree_xy - start
            along = rel @ -u
            lat = np.abs(rel[:, 0] * u[1] - rel[:, 1] * u[0])
            blocking = (along > -1.0) & (along < run + 1.0) & (lat < r_band + 0.5)
            blocking[i] = False
            if not blocking.any() and np.hypot(*start) < 50.0:
                return int(i), start, math.atan2(-u[1], -u[0])
    raise AssertionError("no free run found")


def test_crash_when_flown_straight_into_a_trunk():
    env = ForestTargetEnv(resolution=(18, 32), season="spring")
    env.reset(seed=1)
    i, start, yaw = _trunk_run(env.world)
    env.reset(seed=1, options={"position": [start[0], start[1], 1.8], "yaw": yaw})
    for _ in range(60):
        _, r, term, trunc, info = env.step(np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32))
        if term or trunc:
            break
    assert term and not trunc
    assert info["crash"] and info["crash_cause"] == "trunk" and not info["success"]
    assert r < CRASH_REWARD + 1.0
    # Stopped at contact: the collision cylinder touches the trunk's surface.
    w, p = env.world, info["position"]
    gap = math.hypot(*(p[:2] - w.tree_xy[i])) - w.radius_in_band(p[2] - 0.1, p[2] + 0.1,
                                                                 np.array([i]))[0]
    assert 0.3 - 0.1 < gap <= 0.3


def test_crash_causes_ground_and_ceiling():
    env = ForestTargetEnv(resolution=(18, 32))
    env.reset(seed=0, options={"position": [0.0, 2.5, 1.0]})
    for _ in range(40):
        *_, term, _, info = env.step(np.array([0.0, 0.0, -1.0, 0.0], dtype=np.float32))
        if term:
            break
    assert info["crash_cause"] == "ground"
    # Up: from a point with no crown overhead.
    w = env.world
    for ang in np.linspace(0, 2 * np.pi, 24, endpoint=False):
        xy = 2.5 * np.array([math.cos(ang), math.sin(ang)])
        if (np.hypot(*(w.tree_xy - xy).T) - w.radius_in_band(0.0, 7.0)).min() > 1.0:
            break
    else:
        raise AssertionError("no open sky near the chair")
    env.reset(seed=0, options={"position": [xy[0], xy[1], 5.5]})
    for _ in range(40):
        *_, term, _, info = env.step(np.array([0.0, 0.0, 1.0, 0.0], dtype=np.float32))
        if term:
            break
    assert info["crash_cause"] == "ceiling"


def test_success_when_placed_at_the_chair():
    env = ForestTargetEnv(resolution=(18, 32))
    obs, info = env.reset(seed=4, options={"position": [1.0, 0.5, 1.5]})
    assert info["distance_to_target"] == pytest.approx(math.hypot(1.0, 0.5))
    _, r, term, trunc, info = env.step(np.zeros(4, dtype=np.float32))
    assert term and not trunc
    assert info["success"] and not info["crash"] and info["crash_cause"] == ""
    assert r == pytest.approx(SUCCESS_REWARD, abs=0.05)


def test_action_and_argument_checks():
    env = ForestTargetEnv(resolution=(18, 32))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([np.nan, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([0.0, 0.0, np.inf, 0.0]))
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(3))
    env.step(np.array([5.0, -7.0, 0.0, 0.0]))  # out of range: clipped, no error
    with pytest.raises(ValueError, match="options"):
        env.reset(seed=0, options={"begin": 1})
    with pytest.raises(ValueError, match="start"):
        env.reset(seed=0, options={"start": 4})
    with pytest.raises(ValueError, match="season"):
        env.reset(seed=0, options={"season": "summer"})
    with pytest.raises(ValueError, match="season"):
        ForestTargetEnv(season="monsoon")
    with pytest.raises(ValueError, match="vehicle"):
        ForestTargetEnv(vehicle="m300")
    with pytest.raises(ValueError, match="control_rate"):
        ForestTargetEnv(control_rate=100.0)
    with pytest.raises(ValueError, match="rows"):
        ForestTargetEnv(resolution=(0, 32))


def test_max_deviation_and_max_speed_closed_form():
    # From a start point (a 3 m tree clearance around it), slow forward along the line to
    # the chair while sliding right: the deviation is the lateral offset from that line.
    env = ForestTargetEnv(resolution=(18, 32))
    obs, info = env.reset(seed=6, options={"start": 3})
    s = info["start_position"][:2]
    u = -s / np.linalg.norm(s)  # towards the chair at the origin
    devs, speeds, prev = [], [], 0.0
    action = np.array([0.1, 0.4, 0.0, 0.0], dtype=np.float32)  # 0.3 m/s fwd, 0.6 m/s right
    for _ in range(30):
        obs, _, term, trunc, info = env.step(action)
        assert not term
        rel = info["position"][:2] - s
        devs.append(abs(rel[0] * u[1] - rel[1] * u[0]))  # |cross|: distance to the line
        speeds.append(float(np.linalg.norm(info["velocity"])))
        assert info["max_deviation"] >= prev
        prev = info["max_deviation"]
    assert info["max_deviation"] == pytest.approx(max(devs), rel=1e-9, abs=1e-12)
    assert info["max_speed"] == pytest.approx(max(speeds), rel=1e-9)
    # 3 s at 0.6 m/s to the right, less the velocity loop's lag (~0.4 s).
    assert 0.6 * 2.2 < info["max_deviation"] < 0.6 * 3.0
    assert obs["state"][4] == pytest.approx(0.6, abs=0.05)  # v_right
    # Right of the line (seen along it): the cross product is negative.
    rel = info["position"][:2] - s
    assert rel[0] * u[1] - rel[1] * u[0] > 0  # u x rel < 0 <=> rel is to the right


def test_gaze_targets_and_threat_while_flying_the_expert():
    from guardian_policy.envs.forest.expert import ForestExpert

    env = ForestTargetEnv(resolution=(36, 64))
    expert = ForestExpert()
    obs, info = env.reset(seed=10_001, options={"start": 0})
    expert.reset(10_001)
    seen = {k: 0 for k in ("waypoint", "threat", "path")}
    for _ in range(80):
        assert set(info["gaze_targets"]) <= set(seen)  # out-of-view points are left out
        for k, xy in info["gaze_targets"].items():
            assert xy.shape == (2,) and xy.dtype == np.float64
            assert ((0 <= xy) & (xy <= 1)).all()
            seen[k] += 1
        obs, r, term, trunc, info = env.step(expert.act(obs, info))
        if term or trunc:
            break
    assert seen["waypoint"] > 0 and seen["path"] > 0 and seen["threat"] > 0


def test_reward_is_progress_plus_terminal_bonus():
    env = ForestTargetEnv(resolution=(18, 32))
    obs, info = env.reset(seed=9, options={"start": 1})
    d0 = info["distance_to_target"]
    total = 0.0
    for _ in range(10):
        obs, r, term, trunc, info = env.step(np.array([0.5, 0.0, 0.0, 0.0], dtype=np.float32))
        total += r
    assert not term
    assert total == pytest.approx(PROGRESS_REWARD * (d0 - info["distance_to_target"]))


def test_vector_env_sync():
    envs = gym.make_vec(FOREST_TARGET_ID, num_envs=2, vectorization_mode="sync",
                        resolution=(18, 32))
    try:
        obs, info = envs.reset(seed=[0, 1])
        assert obs["image"].shape == (2, 3, 18, 32)
        assert obs["state"].shape == (2, len(STATE_KEYS))
        assert info["position"].shape == (2, 3)
        for _ in range(3):
            obs, r, term, trunc, info = envs.step(np.zeros((2, 4), dtype=np.float32))
        assert r.shape == (2,) and not term.any()
        assert not np.array_equal(info["position"][0], info["position"][1])
    finally:
        envs.close()


def test_render_rgb_array():
    env = ForestTargetEnv(resolution=(36, 64), render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.array([0.5, 0.0, 0.0, 0.0], dtype=np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (72, 128 + 72, 3)
    assert frame.std() > 5

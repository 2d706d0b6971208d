"""CanyonRun-v0: registration, spaces, determinism, rewards, crashes, argument checks."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env, data_equivalence

import guardian_policy.envs  # noqa: F401  (registers the ids)
from guardian_policy.envs import CANYON_RUN_ID, register_envs
from guardian_policy.envs.canyon.canyon_run import STEP_REWARD, WAYPOINT_REWARD, CanyonRunEnv

SHORT = {"flight_distance": 1200.0}


def _fly(env: gym.Env, actions: np.ndarray, seed: int) -> tuple[list, list]:
    obs, info = env.reset(seed=seed)
    traj, imgs = [info["position"]], [obs["raycast"]]
    for a in actions:
        obs, _, term, trunc, info = env.step(a)
        traj.append(info["position"])
        imgs.append(obs["raycast"])
        if term or trunc:
            break
    return traj, imgs


def test_registration_is_idempotent_and_makes_the_env():
    register_envs()
    register_envs()
    env = gym.make(CANYON_RUN_ID, **SHORT)
    assert env.observation_space["raycast"].shape == (3, 19, 33)
    assert env.observation_space["state"].shape == (9,)
    assert env.action_space.shape == (2,)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    for key in ("position", "velocity", "attitude", "next_waypoint", "obstacle_boxes",
                "centerline_ahead", "distance", "crash", "crash_cause"):
        assert key in info
    env.close()


def test_same_seed_same_actions_bit_identical_even_after_other_episodes():
    rng = np.random.default_rng(0)
    actions = np.clip(rng.normal(0.0, 0.3, (60, 2)), -1, 1).astype(np.float32)
    a = CanyonRunEnv(**SHORT)
    b = CanyonRunEnv(**SHORT)
    _fly(b, actions[:20], seed=5)  # b has flown another episode first
    ta, ia = _fly(a, actions, seed=3)
    tb, ib = _fly(b, actions, seed=3)
    assert len(ta) == len(tb)
    assert all(np.array_equal(x, y) for x, y in zip(ta, tb, strict=True))
    assert all(np.array_equal(x, y) for x, y in zip(ia, ib, strict=True))
    # Another seed is another world.
    centers_3 = a.world.center.copy()
    a.reset(seed=4)
    assert not np.array_equal(centers_3, a.world.center)


def test_reward_structure_matches_counts():
    from guardian_policy.envs.canyon.expert import CanyonExpert

    env = CanyonRunEnv(flight_distance=1500.0)
    expert = CanyonExpert()
    obs, info = env.reset(seed=10_003)
    total, steps, rewards = 0.0, 0, []
    while True:
        obs, r, term, trunc, info = env.step(expert.act(obs, info))
        rewards.append(r)
        total += r
        steps += 1
        if term or trunc:
            break
    for r in rewards:
        k = round((r - STEP_REWARD) / WAYPOINT_REWARD) if r >= STEP_REWARD else 0
        assert r == pytest.approx(k * WAYPOINT_REWARD + STEP_REWARD) or r == pytest.approx(
            round(r / WAYPOINT_REWARD) * WAYPOINT_REWARD)
    crashed = int(info["crash"])
    expected = WAYPOINT_REWARD * info["waypoints_caught"] + STEP_REWARD * (steps - crashed)
    assert total == pytest.approx(expected, abs=1e-9)
    assert info["waypoints_caught"] >= 1


def test_constant_full_roll_crashes_and_is_flagged():
    env = CanyonRunEnv(**SHORT)
    env.reset(seed=1)
    for _ in range(400):
        _, r, term, trunc, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
        if term or trunc:
            break
    assert term and not trunc
    assert info["crash"] is True
    assert info["crash_cause"] in {"wall", "floor", "ceiling", "obstacle", "stall", "overspeed"}
    assert r < STEP_REWARD  # the crashing step earns no step reward


def test_action_checks():
    env = CanyonRunEnv(**SHORT)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([0.0, np.inf]))
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(3))
    env.step(np.array([5.0, -7.0]))  # out of range: clipped, no error
    with pytest.raises(ValueError, match="mode"):
        CanyonRunEnv(mode="tunnel")
    with pytest.raises(ValueError, match="aircraft"):
        CanyonRunEnv(aircraft="glider")


@pytest.mark.parametrize("name", ["flight_distance", "waypoint_spacing"])
@pytest.mark.parametrize("value", [0, 0.0, -100.0, float("inf")])
def test_lengths_must_be_positive_and_zero_is_not_the_default(name, value):
    with pytest.raises(ValueError, match=f"{name} must be a positive number. Got"):
        CanyonRunEnv(**{name: value})


def test_reset_refuses_options_as_forest_target_does():
    env = CanyonRunEnv(**SHORT)
    with pytest.raises(ValueError, match=r"options keys must be among \(\).*Got \['seasn', 'start'\]"):
        env.reset(seed=0, options={"start": 1, "seasn": "winter"})
    env.reset(seed=0, options={})  # nothing asked, nothing ignored
    env.reset(seed=0, options=None)


def test_truncates_at_flight_distance():
    env = CanyonRunEnv(flight_distance=300.0)
    env.reset(seed=2)
    for _ in range(200):
        _, _, term, trunc, info = env.step(np.zeros(2, dtype=np.float32))
        if term or trunc:
            break
    assert trunc and not term
    assert info["distance"] >= 300.0 and not info["crash"]


def test_check_env():
    check_env(CanyonRunEnv(**SHORT), skip_render_check=True)


def test_infos_are_deterministic_and_hold_no_nan():
    a, b = CanyonRunEnv(**SHORT), CanyonRunEnv(**SHORT)
    for env in (a, b):
        env.reset(seed=123)
    for _ in range(5):
        ia = a.step(np.array([0.3, 0.1], dtype=np.float32))[4]
        ib = b.step(np.array([0.3, 0.1], dtype=np.float32))[4]
        assert data_equivalence(ia, ib, exact=True)
        for v in ia.values():
            if isinstance(v, np.ndarray):
                assert not np.isnan(v).any()


def test_render_rgb_array():
    env = CanyonRunEnv(render_mode="rgb_array", **SHORT)
    env.reset(seed=0)
    env.step(np.zeros(2, dtype=np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 5  # not a blank image


def test_c172_flies():
    env = CanyonRunEnv(aircraft="c172x", flight_distance=400.0)
    obs, info = env.reset(seed=0)
    assert 40.0 < info["airspeed"] < 60.0
    for _ in range(50):
        obs, _, term, trunc, info = env.step(np.zeros(2, dtype=np.float32))
        assert not term


def test_pilot_hooks_dt_fov_and_gaze_targets():
    from guardian_policy.envs.canyon.expert import CanyonExpert
    from guardian_policy.envs.canyon.raycast import project_to_image

    env = CanyonRunEnv(control_rate=10.0, fov_deg=(100.0, 50.0), **SHORT)
    assert env.dt == pytest.approx(0.1) and env.fov_deg == (100.0, 50.0)
    assert gym.make(CANYON_RUN_ID, **SHORT).unwrapped.dt == pytest.approx(0.05)
    expert = CanyonExpert(rate_hz=10.0)
    expert.reset(seed=3)
    obs, info = env.reset(seed=10_001)
    seen = {k: 0 for k in ("waypoint", "threat", "path")}
    for _ in range(60):
        g = info["gaze_targets"]
        assert set(g) <= set(seen)  # out-of-view points are left out
        for k, xy in g.items():
            assert xy.shape == (2,) and xy.dtype == np.float64
            assert ((0 <= xy) & (xy <= 1)).all()
            seen[k] += 1
        want = project_to_image(info["next_waypoint"][None], info["position"],
                                *info["attitude"], env.fov_deg, 19, 33)[0]
        if np.isfinite(want).all():
            np.testing.assert_array_equal(g["waypoint"], want)
        else:
            assert "waypoint" not in g
        obs, _, term, trunc, info = env.step(expert.act(obs, info))
        assert not term
    assert seen["waypoint"] > 0 and seen["path"] > 0


def test_foveated_image_and_gaze_targets_share_one_grid():
    """With ``ray_foveation`` the waypoint's gaze target lands on a pixel that sees the
    waypoint (100-500 m ahead, where its sphere spans a pixel or more), as on the even grid;
    projected on the even grid instead it mostly misses: image and gaze use the same map."""
    from guardian_policy.envs.canyon.expert import CanyonExpert
    from guardian_policy.envs.canyon.raycast import project_to_image

    env = CanyonRunEnv(ray_foveation=0.6, flight_distance=3000.0)
    assert env.observation_space["raycast"].shape == (3, 19, 33)
    expert = CanyonExpert()
    expert.reset(seed=1)
    obs, info = env.reset(seed=10_002)
    on, even, n = 0, 0, 0
    for _ in range(600):
        g, d = info["gaze_targets"], np.linalg.norm(info["next_waypoint"] - info["position"])
        if "waypoint" in g and 100.0 < d < 500.0:
            x, y = g["waypoint"]
            on += obs["raycast"][1, int(y * 19), int(x * 33)] > 0
            w = project_to_image(info["next_waypoint"][None], info["position"], *info["attitude"],
                                 env.fov_deg, 19, 33)[0]
            even += np.isfinite(w).all() and obs["raycast"][1, min(int(w[1] * 19), 18), min(int(w[0] * 33), 32)] > 0
            n += 1
        obs, _, term, trunc, info = env.step(expert.act(obs, info))
        if term or trunc:
            break
    # 364 of 364 on this machine (65% on the even grid); near the image's edges a foveated
    # pixel is 8 deg wide, so a flight elsewhere may put a waypoint between two rays
    assert n >= 100
    assert on >= 0.95 * n and even < 0.9 * n

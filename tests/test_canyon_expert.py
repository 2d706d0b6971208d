"""The privileged expert flies a short seeded canyon; world generation is seeded."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guardian_policy.envs.canyon.canyon_run import CanyonRunEnv
from guardian_policy.envs.canyon.expert import _LEVELS, _SPACING, CanyonExpert
from guardian_policy.envs.canyon.world import MODES, CanyonWorld


@pytest.mark.parametrize("seed", [10_000, 10_003])
def test_expert_completes_a_short_canyon(seed):
    env = CanyonRunEnv(flight_distance=2000.0)
    expert = CanyonExpert()
    obs, info = env.reset(seed=seed)
    expert.reset()
    while True:
        obs, _, term, trunc, info = env.step(expert.act(obs, info))
        if term or trunc:
            break
    assert trunc and not info["crash"], info["crash_cause"]
    assert info["waypoints_caught"] >= info["waypoints_total"] - 1 >= 2


def test_expert_action_is_in_the_action_space():
    env = CanyonRunEnv(flight_distance=600.0)
    obs, info = env.reset(seed=10_001)
    a = CanyonExpert().act(obs, info)
    assert env.action_space.contains(a)


@pytest.mark.parametrize("mode", MODES)
def test_world_is_a_function_of_the_seed(mode):
    a = CanyonWorld.generate(7, mode, length=3000.0)
    b = CanyonWorld.generate(7, mode, length=3000.0)
    c = CanyonWorld.generate(8, mode, length=3000.0)
    assert np.array_equal(a.center, b.center) and np.array_equal(a.waypoints, b.waypoints)
    assert len(a.obstacles) == len(b.obstacles)
    assert not np.array_equal(a.center, c.center)
    # Waypoints at 0.4-0.8 of the canyon depth, inside the walls.
    for s, e, h in a.waypoints_canyon:
        d = a.depth_at(s)
        assert 0.4 * d - 1e-9 <= h <= 0.8 * d + 1e-9
        assert abs(e) < a.half_width_at(s, h)
        assert a.collision(s, e, h, 1.0) in ("", "obstacle")


def test_evaluate_expert_summarizes_its_flights():
    from guardian_policy.envs.canyon.evaluate_expert import evaluate

    res = evaluate(episodes=2, first_seed=10_000, progress=False, flight_distance=1500.0)
    rows = res["per_episode"]
    assert [r["seed"] for r in rows] == [10_000, 10_001]
    assert res["crash_rate"] == sum(r["crash"] for r in rows) / 2
    assert res["waypoint_fraction"] == sum(r["caught"] for r in rows) / sum(r["total"] for r in rows)
    assert res["mean_reward"] == sum(r["reward"] for r in rows) / 2


def _half_width_reference(info: dict, ds: float, h: float) -> float:
    """One point: linear between the profiles along the canyon, then np.interp over the levels."""
    prof, depth = info["half_width_ahead"], info["depth_ahead"]
    k = min(max(ds / _SPACING - 1.0, 0.0), len(prof) - 1.0)
    i = min(int(k), len(prof) - 2)
    t = k - i
    row = prof[i] + t * (prof[i + 1] - prof[i])
    return float(np.interp(h / (depth[i] + t * (depth[i + 1] - depth[i])), _LEVELS, row))


@settings(max_examples=200, deadline=None)
@given(st.integers(2, 12), st.integers(0, 2**32 - 1))
def test_vectorized_half_widths_equal_np_interp_exactly(n_profiles, seed):
    rng = np.random.default_rng(seed)
    info = {"half_width_ahead": rng.uniform(20.0, 200.0, (n_profiles, len(_LEVELS))),
            "depth_ahead": rng.uniform(50.0, 300.0, n_profiles)}
    ds = rng.uniform(-50.0, _SPACING * (n_profiles + 2), 16)
    ds[:3] = 0.0, _SPACING, _SPACING * n_profiles  # before the first, on it, on the last profile
    h = rng.uniform(-20.0, 350.0, 16)
    h[3], h[4] = 0.0, info["depth_ahead"][0]  # on the floor and on the rim: the levels' ends
    got = CanyonExpert._half_widths(info, ds, h)
    want = [_half_width_reference(info, a, b) for a, b in zip(ds, h, strict=True)]
    np.testing.assert_array_equal(got, want)
    assert CanyonExpert._half_widths(info, ds[5], h[5:8]).tolist() == [
        _half_width_reference(info, ds[5], b) for b in h[5:8]]


def test_pilot_kwargs_reach_the_expert():
    """``pilot: {name: expert, kwargs: ...}`` in a recording recipe tunes the expert itself."""
    import gymnasium as gym

    import guardian_policy.envs  # noqa: F401  (registers the ids)
    from guardian_policy.pilots import make_pilot

    env = gym.make("guardian_policy/CanyonRun-v0", flight_distance=600.0, control_rate=10.0)
    tuned = make_pilot("expert", env, preferred_clearance=40.0)
    assert isinstance(tuned, CanyonExpert)
    assert tuned.preferred_clearance == 40.0 and tuned.rate_hz == 10.0
    assert make_pilot("expert", env).preferred_clearance == 22.0
    with pytest.raises(TypeError, match="clearence"):
        make_pilot("expert", env, clearence=40.0)


def test_evaluation_cli_flies_the_tuned_expert(tmp_path):
    """``evaluation expert --expert-kwargs`` flies the expert those kwargs build, and says so."""
    import json

    from guardian_policy.pilots.flight import fly
    from guardian_policy.training.evaluation import main

    out = main(["expert", "--first-seed", "10000", "--episodes", "1", "--env-kwargs",
                '{"mode": "regular", "flight_distance": 900.0}', "--expert-kwargs",
                '{"preferred_clearance": 40.0, "k_bank": 2.0}', "--json", str(tmp_path / "e.json")])
    direct, tuned = fly(CanyonExpert(preferred_clearance=40.0, k_bank=2.0),
                        CanyonRunEnv(flight_distance=900.0), 10_000, trace=True)
    _, default = fly(CanyonExpert(), CanyonRunEnv(flight_distance=900.0), 10_000, trace=True)
    assert out["per_episode"][0] == direct
    assert not np.array_equal(tuned["action"], default["action"])  # the kwargs changed the flight
    assert json.loads((tmp_path / "e.json").read_text())["expert_kwargs"]["k_bank"] == 2.0
    with pytest.raises(SystemExit):
        main(["canyon_cfc", "--expert-kwargs", "{}"])

"""The privileged expert flies a short seeded canyon; world generation is seeded."""

from __future__ import annotations

import numpy as np
import pytest

from guardian_policy.envs.canyon.canyon_run import CanyonRunEnv
from guardian_policy.envs.canyon.expert import CanyonExpert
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

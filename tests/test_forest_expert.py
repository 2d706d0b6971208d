"""ForestTarget's privileged expert flies to the chair; forests are seeded; the evaluator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from guardian_policy.envs.forest.evaluate_expert import fly_expert
from guardian_policy.envs.forest.expert import ForestExpert
from guardian_policy.envs.forest.forest_target import ForestTargetEnv
from guardian_policy.envs.forest.world import SEASONS, ForestParams, ForestWorld

TINY = {"resolution": (9, 16)}  # the expert reads info only


@pytest.mark.parametrize(("seed", "start"), [(10_002, 0), (10_003, 2), (10_007, 1),
                                             (10_011, 3)])
def test_expert_reaches_the_chair(seed, start):
    env = ForestTargetEnv(**TINY)
    rec = fly_expert(env, ForestExpert(), seed, start)
    assert rec["success"] and not rec["crash"], rec
    assert rec["time"] < 40.0
    assert rec["max_speed"] <= 3.5


def test_expert_action_is_in_the_action_space():
    env = ForestTargetEnv(**TINY)
    obs, info = env.reset(seed=10_001)
    a = ForestExpert().act(obs, info)
    assert env.action_space.contains(a)


def test_free_distance_past_one_tree():
    ex = ForestExpert(margin=0.5)
    obstacles = np.array([[10.0, 0.0, 0.5]])  # extent 0.5 m, 10 m east
    free = ex.free_distance(np.zeros(2), np.array([0.0, math.pi / 2, math.pi]), obstacles,
                            drone_radius=0.3)
    assert free[0] == pytest.approx(10.0 - (0.5 + 0.3 + 0.5))  # straight at it
    assert np.isinf(free[1]) and np.isinf(free[2])  # beside it, away from it


@pytest.mark.parametrize("season", SEASONS)
def test_world_is_a_function_of_the_seed_and_keeps_clearances(season):
    a = ForestWorld.generate(7, season)
    b = ForestWorld.generate(7, season)
    c = ForestWorld.generate(8, season)
    assert np.array_equal(a.tree_xy, b.tree_xy) and np.array_equal(a.starts, b.starts)
    assert not np.array_equal(a.tree_xy, c.tree_xy)
    p = ForestParams()
    dist = np.linalg.norm(a.starts[:, :2], axis=1)
    assert ((p.start_distance[0] <= dist) & (dist <= p.start_distance[1])).all()
    # Nothing below clear_height within `clearance` of a start point or the chair.
    extent = a.radius_in_band(0.0, p.clear_height)
    for c_xy in np.concatenate([a.starts[:, :2], [[0.0, 0.0]]]):
        gap = np.hypot(*(a.tree_xy - c_xy).T) - extent
        assert gap.min() >= p.clearance - 1e-9
        assert a.collision(np.array([*c_xy, 1.8]), 0.3, 0.1) == ""
    # Trunks are spaced; the forest is dense enough that the pilot must weave.
    d = np.hypot(*(a.tree_xy[:, None] - a.tree_xy[None]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    assert d.min() >= p.min_spacing
    assert 0.02 < a.num_trees / (2 * p.half_size) ** 2 < 0.04


def test_evaluate_summarizes_its_flights():
    from guardian_policy.envs.forest.evaluate_expert import evaluate

    res = evaluate(seeds=1, first_seed=10_005, starts=(0,), progress=False, resolution=(9, 16))
    (rec,) = res["per_flight"]
    assert (rec["seed"], rec["start"]) == (10_005, 0)
    assert res["success_rate"] == float(rec["success"])
    assert res["crash_rate"] == float(rec["crash"])
    assert res["flights"] == 1

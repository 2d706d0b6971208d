"""ForestTarget's privileged expert flies to the chair; forests are seeded; the evaluator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from guardian_policy.envs.forest.evaluate_expert import InViewExpert, fly_expert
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


# ----------------------------------------------------------------- the in-view expert
def _info(trees: list[tuple[float, float, float]], yaw: float = 0.0) -> dict:
    rows = np.zeros((24, 4))
    rows[: len(trees), :3] = np.reshape(trees, (-1, 3))
    return {"obstacles": rows, "obstacles_num": len(trees), "position": np.array([0.0, 0.0, 1.8]),
            "attitude": np.array([0.0, 0.0, yaw])}


class _Recorder:
    """A base pilot that keeps the trees it was told of."""

    def __init__(self) -> None:
        self.told: list[list[tuple[float, float]]] = []

    def reset(self, seed=None) -> None:
        self.told = []

    def act(self, obs, info) -> np.ndarray:
        rows = np.asarray(info["obstacles"])[: int(info["obstacles_num"])]
        self.told.append([tuple(r) for r in rows[:, :2].tolist()])
        return np.zeros(4, dtype=np.float32)


@settings(max_examples=300, deadline=None)
@given(x=st.floats(-30, 30), y=st.floats(-30, 30), extent=st.floats(0.05, 1.5),
       yaw=st.floats(-math.pi, math.pi), fov=st.floats(20.0, 170.0))
def test_a_tree_is_shown_when_some_point_of_its_trunk_is_in_the_field_of_view(x, y, extent, yaw, fov):
    dist = math.hypot(x, y)
    assume(dist > extent + 0.05)
    pilot = InViewExpert(_Recorder(), fov_deg=fov)
    shown = bool(pilot.shown(_info([(x, y, extent)], yaw))[0])
    # brute force: the bearings of 20,000 points on the trunk's circle against the boresight
    a = np.linspace(0, 2 * np.pi, 20_000, endpoint=False)
    bearings = np.arctan2(y + extent * np.sin(a), x + extent * np.cos(a)) - yaw
    off = np.abs((bearings + np.pi) % (2 * np.pi) - np.pi)
    nearest = float(off.min())
    assume(abs(nearest - math.radians(fov) / 2) > 2e-3)  # the sampled circle resolves ~3e-4 rad
    assert shown == (nearest <= math.radians(fov) / 2)


def test_view_range_hides_far_trees_and_memory_keeps_a_tree_that_left_the_view():
    base = _Recorder()
    pilot = InViewExpert(base, fov_deg=90.0, view_range=10.0, memory_s=0.3, dt=0.1)
    pilot.reset(0)
    near, far = (5.0, 0.0, 0.3), (20.0, 0.0, 0.3)
    pilot.act(None, _info([near, far], yaw=0.0))  # both ahead: only the near one resolved
    assert base.told[-1] == [(5.0, 0.0)]
    for _ in range(3):  # turned away: remembered 0.3 s = 3 steps
        pilot.act(None, _info([near, far], yaw=math.pi))
        assert base.told[-1] == [(5.0, 0.0)]
    pilot.act(None, _info([near, far], yaw=math.pi))
    assert base.told[-1] == []
    pilot.reset(0)  # a new flight forgets
    pilot.act(None, _info([near], yaw=math.pi))
    assert base.told[-1] == []


def test_in_view_expert_with_the_whole_horizon_flies_as_the_expert():
    env = ForestTargetEnv(**TINY)
    obs, info = env.reset(seed=10_002, options={"start": 1})
    expert, limited = ForestExpert(), InViewExpert(ForestExpert(), fov_deg=360.0, dt=env.dt)
    expert.reset(), limited.reset()
    for _ in range(60):
        a = expert.act(obs, info)
        np.testing.assert_array_equal(limited.act(obs, info), a)
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break


def test_in_view_expert_rejects_bad_arguments():
    with pytest.raises(ValueError, match="fov_deg"):
        InViewExpert(ForestExpert(), fov_deg=0.0)
    with pytest.raises(ValueError, match="view_range"):
        InViewExpert(ForestExpert(), view_range=-1.0)
    with pytest.raises(ValueError, match="memory_s"):
        InViewExpert(ForestExpert(), memory_s=-1.0)


def test_a_hidden_chair_is_searched_for_towards_the_side_it_was_last_seen_on():
    base = _Recorder()
    pilot = InViewExpert(base, fov_deg=90.0, memory_s=0.1, dt=0.1, hide_chair=True)
    pilot.reset(0)
    info = _info([], yaw=0.0)
    info["target_position"] = np.array([10.0, 2.0, 0.0])  # ahead, a little left: shown
    pilot.act(None, info)
    assert len(base.told) == 1  # the base pilot flies while the chair is known
    info["attitude"] = np.array([0.0, 0.0, -math.pi / 2])  # turned right: the chair is behind the left shoulder
    pilot.act(None, info)  # remembered one step
    assert len(base.told) == 2
    a = pilot.act(None, info)
    assert len(base.told) == 2  # unknown: the search, not the base pilot
    assert a[0] == 0.0 and a[1] == 0.0 and a[3] == -1.0  # stopped, turning left (yaw rate right < 0)

"""A person flying ForestTarget's drone (guardian_policy.envs.forest.teleoperator): a cruise
speed chosen per flight with the spread of the paper's field pilots, the steering law's
slowing near trunks, corrections in discrete moves, and the simulated pilots built on it."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import guardian_policy.envs  # noqa: F401  (registers the envs)
from guardian_policy.envs import EnvSpec
from guardian_policy.envs.canyon.expert import CanyonExpert
from guardian_policy.envs.forest.evaluate_expert import fly_expert
from guardian_policy.envs.forest.forest_target import ForestTargetEnv
from guardian_policy.envs.forest.teleoperator import ForestTeleoperator
from guardian_policy.pilots import make_intent, make_pilot

MAX_SPEED = 3.0  # ForestTarget's default forward speed scale (m/s)


def _info(position=(0.0, 0.0), velocity=(0.0, 0.0), trees=()) -> dict:
    """A ForestTarget info: the drone at ``position`` (1.8 m up, facing +x), the chair 50 m
    ahead, ``trees`` rows (x, y, extent)."""
    rows = np.array([[x, y, 0.0, e] for x, y, e in trees], dtype=np.float64).reshape(-1, 4)
    return {"position": np.array([*position, 1.8]), "velocity": np.array([*velocity, 0.0]),
            "attitude": np.zeros(3), "target_position": np.array([position[0] + 50.0, 0.0, 0.0]),
            "obstacles": rows, "obstacles_num": len(rows), "drone_radius": 0.25}


def test_cruise_speed_per_flight_has_the_field_pilots_spread():
    person = ForestTeleoperator()
    speeds = []
    for seed in range(4000):
        person.reset(seed)
        speeds.append(person.cruise_speed)
    speeds = np.array(speeds)
    logs = np.log(speeds)
    # lognormal(log 1.5, 0.33): standard errors 0.005 (mean) and 0.004 (spread) at n = 4000
    assert logs.mean() == pytest.approx(math.log(1.5), abs=0.02)
    assert logs.std() == pytest.approx(0.33, abs=0.02)
    # the paper's people alone: max(v) 1.56 +- 0.52 m/s
    assert speeds.mean() == pytest.approx(1.56, abs=0.08)
    assert speeds.std() == pytest.approx(0.52, abs=0.06)
    assert speeds.min() >= 0.6 and speeds.max() <= 3.0


def test_a_flight_speed_is_a_function_of_its_seed():
    a, b = ForestTeleoperator(), ForestTeleoperator()
    a.reset(11)
    b.reset(11)
    assert a.cruise_speed == b.cruise_speed
    b.reset(12)
    assert a.cruise_speed != b.cruise_speed


def test_clearance_is_the_gap_to_the_nearest_trunk():
    person = ForestTeleoperator()
    # trunks of extent 0.5 m at 5 m and 3 m, rotors 0.25 m: gaps 4.25 and 2.25 m
    assert person.clearance(_info(trees=[(5.0, 0.0, 0.5), (0.0, -3.0, 0.5)])) == pytest.approx(2.25)
    assert person.clearance(_info()) == math.inf


@pytest.mark.parametrize(("clearance", "ratio"), [(math.inf, 1.0), (3.0, 1.0), (2.0, 1.0),
                                                  (1.0, 0.5), (0.4, 0.3), (0.0, 0.3)])
def test_steering_law_speed_proportional_to_clearance(clearance, ratio):
    person = ForestTeleoperator(comfort_clearance=2.0, min_speed_ratio=0.3)
    person.reset(5)
    assert person.speed_for(clearance) == pytest.approx(ratio * person.cruise_speed)


def test_commanded_speed_is_the_cruise_in_the_open_and_slowed_beside_a_trunk():
    person = ForestTeleoperator()
    person.reset(3)
    v = person.cruise_speed
    u = person.act(None, _info(velocity=(v, 0.0)))
    assert u[0] * MAX_SPEED == pytest.approx(v, rel=1e-5)
    # a trunk 1.75 m to the side, clear of the flight line: clearance 1 m -> half speed
    person.reset(3)
    u = person.act(None, _info(velocity=(v, 0.0), trees=[(0.0, 1.75, 0.5)]))
    assert u[0] * MAX_SPEED == pytest.approx(0.5 * v, rel=1e-5)


def test_the_plan_is_revised_in_discrete_moves_held_in_between():
    person = ForestTeleoperator(correction_interval_s=(0.2, 0.5))
    person.reset(0)
    commands = []
    for k in range(1200):
        # a drone drifting sideways: every fresh plan differs from the last
        commands.append(person.act(None, _info(position=(0.0, 0.002 * k), velocity=(1.0, 0.0))))
    changed = [k for k in range(1, len(commands)) if not np.array_equal(commands[k], commands[k - 1])]
    gaps = np.diff([0, *changed])
    # an interval u ~ U(0.2, 0.5) s runs ceil(u / 0.1) control steps: 3, 4 or 5 (2 at u = 0.2 exactly)
    assert set(gaps.tolist()) <= {2, 3, 4, 5}
    assert gaps.mean() == pytest.approx(4.0, abs=0.2)


def test_the_teleoperator_alone_reaches_the_chair():
    env = ForestTargetEnv(resolution=(9, 16))
    person = ForestTeleoperator.for_env(env)
    for seed, start in ((10_002, 0), (10_003, 2), (10_007, 1), (10_011, 3)):
        rec = fly_expert(env, person, seed, start)
        assert rec["success"] and not rec["crash"], rec
        # the speed it chose for the flight bounds its flight (velocity tracking overshoots little)
        assert rec["max_speed"] <= 1.2 * person.cruise_speed + 0.2, (rec, person.cruise_speed)


def test_simulated_pilots_fly_the_env_human_intent():
    forest = gym.make("guardian_policy/ForestTarget-v0", resolution=(9, 16))
    pilot = make_pilot("intermediate", forest)
    assert isinstance(pilot.controller, ForestTeleoperator)
    assert pilot.controller.dt == pytest.approx(0.1)
    canyon = gym.make("guardian_policy/CanyonRun-v0")
    assert isinstance(make_intent(canyon), CanyonExpert)  # no human_intent: the expert
    assert isinstance(make_pilot("intermediate", canyon).controller, CanyonExpert)


@pytest.mark.parametrize("bad", [("speed_median", 0.0), ("speed_sigma", -0.1), ("min_speed_ratio", 0.0),
                                 ("speed_range", (2.0, 1.0)), ("correction_interval_s", (0.0, 0.5)),
                                 ("dt", 0.0)])
def test_bad_arguments_are_named(bad):
    name, value = bad
    with pytest.raises(ValueError, match=name):
        ForestTeleoperator(**{name: value})


def test_env_spec_checks_human_intent():
    with pytest.raises(ValueError, match="human_intent"):
        EnvSpec(env_id="x/Y-v0", name="Y", image_key="image", action_names=("a",), human_intent="no_colon")

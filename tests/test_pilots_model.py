"""Simulated human pilot and classic pilots on synthetic tasks with known answers."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guardian_policy.pilots import (
    GazeSample,
    HumanProfile,
    LaggyPilot,
    NoisyPilot,
    NoopPilot,
    Pilot,
    SensorLimitedPilot,
    SimulatedHumanPilot,
    load_profiles,
    sanitize_gaze,
)

DT = 0.05


class Follow(Pilot):
    """Task controller whose intention is info["target"] (a step input for the pilot)."""

    def act(self, observation, info):
        return np.array([info["target"], 0.0], dtype=np.float32)


def quiet(**kw) -> HumanProfile:
    base = dict(name="q", motor_noise=0.0, gain=1.0, distraction_rate_per_min=0.0,
                blink_rate_per_min=0.0)
    base.update(kw)
    return HumanProfile(**base)


@pytest.mark.parametrize("delay,anticipation", [(0.15, 0.0), (0.23, 0.0), (0.4, 0.0), (0.3, 0.4)])
def test_step_response_delay_matches_profile(delay, anticipation):
    pilot = SimulatedHumanPilot(Follow(), quiet(reaction_delay_s=delay, anticipation=anticipation), dt=DT)
    pilot.reset(0)
    t_step, outs = 1.0, []
    for k in range(60):
        t = k * DT
        outs.append(pilot.act(None, {"target": 1.0 if t >= t_step else 0.0})[0])
    outs = np.array(outs)
    # time the response crosses half of the step, interpolated between control steps
    k = int(np.argmax(outs >= 0.5))
    t_half = (k - 1 + (0.5 - outs[k - 1]) / (outs[k] - outs[k - 1])) * DT
    # the sampled input step, interpolated the same way, crosses one half at t_step - dt / 2
    measured = t_half - (t_step - DT / 2)
    expected = delay * (1 - anticipation)
    assert abs(measured - expected) <= 0.2 * expected


@pytest.mark.parametrize("name", ["novice_overloaded", "intermediate"])
def test_distraction_fraction_matches_profile(name):
    profile = load_profiles()[name]
    pilot = SimulatedHumanPilot(Follow(), profile, dt=DT)
    pilot.reset(3)
    steps = int(1.5 * 3600 / DT)  # an hour and a half of simulated flight
    distracted = 0
    for _ in range(steps):
        pilot.act(None, {"target": 0.0})
        distracted += pilot.distracted
    assert abs(distracted / steps - profile.expected_distraction_fraction) <= 0.2 * profile.expected_distraction_fraction


def _targets(t):
    return {"waypoint": np.array([0.3 + 0.1 * math.sin(t), 0.4]), "path": np.array([0.5, 0.5])}


def test_attentive_gaze_stays_on_targets_and_leaves_view_when_distracted():
    profile = quiet(distraction_rate_per_min=6.0, distraction_s=1.5, blink_rate_per_min=0.0,
                    target_weights={"waypoint": 1.0})
    pilot = SimulatedHumanPilot(Follow(), profile, dt=DT)
    pilot.reset(1)
    near, off, attentive_valid, distracted_samples = [], [], 0, 0
    onset = None
    for k in range(20 * 60 * 20):
        t = k * DT
        info = {"target": 0.0, "gaze_targets": _targets(t)}
        was_distracted = pilot.distracted
        pilot.act(None, info)
        g = pilot.gaze(t + DT / 2)
        if was_distracted and onset is None:
            onset = t
        if not was_distracted:
            onset = None
        # skip the saccades to and from the panel (up to about 0.2 s each)
        if was_distracted and pilot.distracted and t - onset > 0.25 and t - pilot._distraction_end < -0.3:
            distracted_samples += 1
            off.append(not g.valid)
        elif not was_distracted and not pilot.reorienting and g.valid:
            attentive_valid += 1
            near.append(math.hypot(g.x - _targets(t)["waypoint"][0], g.y - 0.4))
    assert distracted_samples > 100 and np.mean(off) > 0.95  # off the view: invalid samples
    # within about 2 degrees (fixation noise 1 degree on a 120 x 60 degree view) most of the time
    assert np.median(near) < 2.0 / 60.0


def test_blinks_give_invalid_samples_at_the_configured_rate():
    profile = quiet(blink_rate_per_min=15.0, blink_s=0.2, gaze_rate_hz=100.0)
    pilot = SimulatedHumanPilot(Follow(), profile, dt=DT)
    pilot.reset(2)
    samples = []
    for k in range(int(600 / DT)):
        pilot.act(None, {"target": 0.0, "gaze_targets": _targets(k * DT)})
        samples += [pilot.gaze(k * DT + j * 0.01 + 1e-6) for j in range(5)]
    invalid = np.mean([not s.valid for s in samples])
    expected = 0.2 / (0.2 + 60 / 15.0)
    assert 0.7 * expected < invalid < 1.3 * expected
    assert np.allclose(np.diff([s.t for s in samples]), 0.01, atol=1e-6)  # the tracker's 100 Hz


@settings(max_examples=200, deadline=None)
@given(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.none(), st.text(max_size=2)),
       st.floats(allow_nan=True, allow_infinity=True))
def test_bad_gaze_becomes_invalid_never_raises(x, y):
    s = sanitize_gaze(0.0, x, y)
    assert isinstance(s, GazeSample)
    if s.valid:
        assert 0 <= s.x <= 1 and 0 <= s.y <= 1


def test_profiles_are_ordered_by_overload():
    profiles = list(load_profiles().values())
    assert len(profiles) == 6
    fractions = [p.expected_distraction_fraction for p in profiles]
    delays = [p.effective_delay_s for p in profiles]
    assert fractions == sorted(fractions, reverse=True)
    assert delays == sorted(delays, reverse=True)
    assert all(0.1 <= p.reaction_delay_s <= 0.4 for p in profiles)
    assert all(60 <= p.gaze_rate_hz <= 120 for p in profiles)


def test_bad_profile_field_is_named():
    with pytest.raises(ValueError, match="reaction_delay_s"):
        quiet(reaction_delay_s=-1.0)
    with pytest.raises(ValueError, match="profile must be one of"):
        SimulatedHumanPilot(Follow(), "astronaut")


def test_profiles_ship_inside_the_package():
    from pathlib import Path

    import guardian_policy
    from guardian_policy.pilots.simulated_human import PROFILES_PATH

    assert PROFILES_PATH.is_file()
    assert PROFILES_PATH.resolve().is_relative_to(Path(guardian_policy.__file__).resolve().parent)


def test_a_profiles_file_of_ones_own(tmp_path):
    from guardian_policy.pilots import make_pilot, pilot_names
    from guardian_policy.pilots.base import Pilot as BasePilot

    mine = tmp_path / "mine.yaml"
    mine.write_text("profiles:\n  astronaut:\n    reaction_delay_s: 0.12\n    gain: 1.0\n")
    assert list(load_profiles(mine)) == ["astronaut"]
    pilot = SimulatedHumanPilot(Follow(), "astronaut", dt=DT, profiles_file=mine)
    assert pilot.profile.reaction_delay_s == 0.12
    assert "astronaut" in pilot_names(mine) and "astronaut" not in pilot_names()

    class Env:  # the smallest env make_pilot accepts: an id with an expert, dt, fov
        spec = type("Spec", (), {"id": "guardian_policy/CanyonRun-v0"})()
        dt, fov_deg = DT, (120.0, 60.0)

    flying = make_pilot("astronaut", Env(), profiles_file=mine)
    assert isinstance(flying, BasePilot) and flying.profile.name == "astronaut"
    with pytest.raises(FileNotFoundError, match="path: pilot profiles file .*nowhere.yaml"):
        load_profiles(tmp_path / "nowhere.yaml")
    with pytest.raises(ValueError, match=r"pilot.name must be one of .*astronaut.*Got 'novice'"):
        make_pilot("novice", Env(), profiles_file=mine)
    with pytest.raises(TypeError, match="path must be"):
        load_profiles(3)


class Const(Pilot):
    def act(self, observation, info):
        return np.array([0.5, -0.5], dtype=np.float32)


def test_noisy_pilot_replaces_actions_at_rate_eps():
    p = NoisyPilot(Const(), eps=0.3)
    p.reset(0)
    replaced = np.mean([not np.allclose(p.act(None, {}), [0.5, -0.5]) for _ in range(4000)])
    assert abs(replaced - 0.3) < 0.03


def test_laggy_pilot_repeats_with_probability():
    class Counter(Pilot):
        k = 0

        def act(self, observation, info):
            self.k += 1
            return np.array([self.k, 0.0], dtype=np.float32)

    p = LaggyPilot(Counter(), p_repeat=0.8)
    p.reset(0)
    acts = [p.act(None, {})[0] for _ in range(4000)]
    repeats = np.mean(np.diff(acts) == 0)
    assert abs(repeats - 0.8) < 0.03


def test_a_wrapped_pilot_keeps_its_bases_eyes_and_a_base_without_gaze_has_none():
    class Eyes(Const):
        def gaze(self, t):
            return GazeSample(t, 0.25, 0.75, True)

    class DuckExpert:  # what make_pilot accepts from a user's EnvSpec: act and reset only
        def reset(self, seed=None):
            pass

        def act(self, observation, info):
            return np.zeros(2, np.float32)

    assert NoisyPilot(Eyes()).gaze(1.5) == GazeSample(1.5, 0.25, 0.75, True)
    for wrapped in (NoisyPilot(DuckExpert()), LaggyPilot(DuckExpert())):
        sample = wrapped.gaze(2.0)
        assert sample.t == 2.0 and not sample.valid and math.isnan(sample.x) and math.isnan(sample.y)


def test_noop_and_sensor_limited():
    assert np.array_equal(NoopPilot(2).act(None, {}), [0, 0])

    class Sees(Pilot):
        def act(self, observation, info):
            return np.array([0.0 if math.isnan(info["obstacle_distance"]) else 1.0, info["obstacle_kind"]])

    p = SensorLimitedPilot(Sees(), ["obstacle_distance", "obstacle_kind"])
    assert np.array_equal(p.act(None, {"obstacle_distance": 20.0, "obstacle_kind": 2}), [0.0, 0.0])
    # hidden only while farther than a sensor's range
    near = SensorLimitedPilot(Sees(), ["obstacle_distance", "obstacle_kind"],
                              hide_when=lambda info: info["obstacle_distance"] > 300.0)
    assert np.array_equal(near.act(None, {"obstacle_distance": 500.0, "obstacle_kind": 2}), [0.0, 0.0])
    assert np.array_equal(near.act(None, {"obstacle_distance": 200.0, "obstacle_kind": 2}), [1.0, 2.0])
    assert dataclasses.is_dataclass(load_profiles()["veteran"])


def test_the_range_limited_expert_flies_as_the_expert_when_its_range_covers_everything():
    """With a range beyond any obstacle the range-limited expert's flight is the expert's, to
    the bit (same machine, same process): the wrapper passes reset and info through untouched;
    a range that is not a positive distance is refused."""
    from guardian_policy.envs.canyon.evaluate_expert import evaluate

    full = evaluate(1, first_seed=7, progress=False, max_steps=200)["per_episode"][0]
    wide = evaluate(1, first_seed=7, progress=False, max_steps=200, obstacle_range=1e9)["per_episode"][0]
    assert full == wide
    with pytest.raises(ValueError, match="obstacle_range"):
        evaluate(1, progress=False, obstacle_range=0.0)


def test_network_pilot_flies_a_guardian_policy_with_its_state():
    import torch

    from guardian_policy.pilots import NetworkPilot
    from guardian_policy.policies import GuardianConfig, GuardianPolicy

    torch.manual_seed(0)
    net = GuardianPolicy(GuardianConfig())
    pilot = NetworkPilot(net, observation_key="raycast")
    obs = [{"raycast": np.random.default_rng(k).random((3, 19, 33), dtype=np.float32)} for k in range(4)]
    actions = [pilot.act(o, {}) for o in obs]
    # the same sequence through the network in recurrent mode gives the same actions
    from tensordict import TensorDict
    from torchrl.modules import set_recurrent_mode

    seq = TensorDict({"observation": torch.stack([torch.from_numpy(o["raycast"]) for o in obs])[None],
                      "is_init": torch.tensor([[[True], [False], [False], [False]]])}, [1, 4])
    with set_recurrent_mode(True), torch.no_grad():
        ref = net(seq)["action"][0].numpy()
    np.testing.assert_allclose(np.stack(actions), ref, atol=1e-5)
    g = pilot.gaze(0.2)
    assert g.valid and 0 <= g.x <= 1
    pilot.reset()
    np.testing.assert_allclose(pilot.act(obs[0], {}), ref[0], atol=1e-5)
    # without a key it finds the one (C, H, W) entry, beside a state vector
    found = NetworkPilot(net)
    np.testing.assert_allclose(found.act({**obs[0], "state": np.zeros(9, np.float32)}, {}), ref[0], atol=1e-5)
    assert found.key == "raycast"
    with pytest.raises(ValueError, match="observation_key"):
        NetworkPilot(net).act({"a": obs[0]["raycast"], "b": obs[1]["raycast"]}, {})


def test_overload_raises_crash_rate_on_canyonrun():
    """The most overloaded profile crashes more often than a proficient one on the same canyons."""
    from guardian_policy.apps.demo import summarize
    from guardian_policy.apps.fly import fly_many

    results = fly_many("guardian_policy/CanyonRun-v0", ["novice_overloaded", "proficient"], range(200, 208),
                       workers=2, env_kwargs={"flight_distance": 3000.0}, progress=False)
    table = summarize(results)
    assert table["novice_overloaded"]["crash_rate"] > table["proficient"]["crash_rate"]
    assert table["novice_overloaded"]["distracted_fraction"] > table["proficient"]["distracted_fraction"]


def test_profile_names_never_shadow_scripted_pilots():
    import guardian_policy.recording  # noqa: F401  (registers the recording-only pilots)
    from guardian_policy.pilots.registry import pilot_names

    names = pilot_names()
    scripted = {"expert", "noisy", "laggy", "noop", "sensor_limited", "toy", "replay"}
    assert len(names) == len(set(names)) and scripted <= set(names) and not set(load_profiles()) & scripted

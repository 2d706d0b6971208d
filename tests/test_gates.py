"""Baseline gates: time-to-collision risk filter, random interventions, constant blend."""

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from guardian_policy.coop.decision import Decider, DecisionInputs
from guardian_policy.coop.gates import (
    ConstantGate,
    RandomGate,
    TimeToCollisionGate,
    blend_to_intervention,
    central_window,
    time_to_collision,
)
from guardian_policy.coop.switch import InterventionSwitch, SwitchConfig, SwitchReason

MAX_RANGE, CRUISE = 800.0, 110.0


def _obs(hits, B=None, H=19, W=33):
    """(B, 3, H, W) ray images with hits {(b, row, col): distance_m}."""
    B = B if B is not None else 1 + max((b for b, _, _ in hits), default=0)
    obs = torch.zeros(B, 3, H, W)
    for (b, r, c), d in hits.items():
        obs[b, 0, r, c] = 1.0 - d / MAX_RANGE
    return obs


def _ahead(distances):
    """One image per distance (None: nothing hit), the hit on the center ray."""
    obs = torch.zeros(len(distances), 3, 19, 33)
    for b, d in enumerate(distances):
        if d is not None:
            obs[b, 0, 9, 16] = 1.0 - d / MAX_RANGE
    return obs


# ------------------------------------------------------------------ time to collision


def test_time_to_collision_closed_form():
    obs = _obs({(0, 9, 16): 220.0, (0, 8, 15): 400.0, (1, 10, 17): 55.0, (2, 0, 0): 10.0})
    speed = torch.tensor([110.0, 50.0, 100.0])
    ttc = time_to_collision(obs, speed, MAX_RANGE, (slice(6, 13), slice(14, 19)))
    torch.testing.assert_close(ttc[:2], torch.tensor([220.0 / 110.0, 55.0 / 50.0]))
    assert math.isinf(ttc[2])  # the corner hit lies outside the window
    full = time_to_collision(obs, 100.0, MAX_RANGE)
    torch.testing.assert_close(full, torch.tensor([2.2, 0.55, 0.1]))


def test_time_to_collision_not_closing_and_empty():
    obs = _obs({(0, 9, 16): 100.0, (1, 9, 16): 100.0}, B=3)
    ttc = time_to_collision(obs, torch.tensor([0.0, -5.0, 100.0]), MAX_RANGE)
    assert torch.isinf(ttc).all()


def test_time_to_collision_bad_arguments():
    obs = torch.zeros(2, 3, 19, 33)
    with pytest.raises(ValueError, match="observation"):
        time_to_collision(torch.zeros(3, 19, 33), 1.0, MAX_RANGE)
    with pytest.raises(ValueError, match="max_range"):
        time_to_collision(obs, 1.0, 0.0)
    with pytest.raises(ValueError, match="speed"):
        time_to_collision(obs, torch.ones(3), MAX_RANGE)
    with pytest.raises(ValueError, match="window"):
        time_to_collision(obs, 1.0, MAX_RANGE, (slice(5, 5), slice(None)))
    with pytest.raises(TypeError, match="window"):
        time_to_collision(obs, 1.0, MAX_RANGE, (1, 2))


def test_central_window():
    assert central_window(19, 33, 0.35, 0.2) == (slice(6, 13), slice(13, 20))
    assert central_window(4, 4, 0.5, 0.1) == (slice(1, 3), slice(1, 3))
    assert central_window(5, 5, 1.0, 1.0) == (slice(0, 5), slice(0, 5))
    with pytest.raises(ValueError, match="rows_frac"):
        central_window(19, 33, 0.0, 0.2)
    with pytest.raises(ValueError, match="cols_frac"):
        central_window(19, 33, 0.5, 1.5)


def test_default_window_is_the_cone_around_the_nose():
    gate = TimeToCollisionGate(2.0, MAX_RANGE, CRUISE)
    # 19 rows over 60 deg (3.33 deg apart), 33 columns over 120 deg (3.75 deg apart):
    # the rays within 10 deg of the nose.
    assert gate.window(19, 33) == (slice(6, 13), slice(14, 19))
    gate = TimeToCollisionGate(2.0, MAX_RANGE, CRUISE, rows_frac=1.0, cols_frac=0.2)
    assert gate.window(19, 33) == (slice(0, 19), slice(13, 20))


def test_ttc_gate_triggers_exactly_under_threshold():
    gate = TimeToCollisionGate(2.0, MAX_RANGE, 100.0)
    # at cruise speed: 199 m -> 1.99 s, 200 m -> 2 s (not below), 201 m, nothing hit
    I = gate.step(_ahead([199.0, 200.0, 201.0, None, 5.0]), None)
    assert I.tolist() == [1.0, 0.0, 0.0, 0.0, 1.0]
    torch.testing.assert_close(gate.last_ttc[:3], torch.tensor([1.99, 2.0, 2.01]))
    # airspeed from the state: the same 150 m is 1.5 s at cruise, 3 s at half of it
    gate = TimeToCollisionGate(2.0, MAX_RANGE, 100.0)
    state = torch.tensor([[1.0, 0.5], [0.5, 0.5], [float("nan"), 0.5]])
    assert gate.step(_ahead([150.0] * 3), state).tolist() == [1.0, 0.0, 1.0]


def test_ttc_gate_ignores_hits_outside_the_window():
    gate = TimeToCollisionGate(2.0, MAX_RANGE, 100.0)
    obs = _obs({(0, 9, 0): 10.0, (1, 0, 16): 10.0, (2, 9, 18): 10.0})
    assert gate.step(obs, None).tolist() == [0.0, 0.0, 1.0]


def test_ttc_gate_hysteresis():
    gate = TimeToCollisionGate(2.0, MAX_RANGE, 100.0, hysteresis_s=0.5)
    ttcs = [2.2, 1.9, 2.1, 2.45, 2.55, 2.1, 1.95]
    got = [gate.step(_ahead([100.0 * t]), None).item() for t in ttcs]
    # enters below 2 s only, leaves above 2.5 s only
    assert got == [0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 1.0]


def test_ttc_gate_min_dwell():
    gate = TimeToCollisionGate(2.0, MAX_RANGE, 100.0, min_dwell_s=0.2, dt=0.05)  # 4 steps
    ttcs = [1.0, 3.0, 3.0, 3.0, 3.0, 1.0, 3.0]
    got = [gate.step(_ahead([100.0 * t]), None).item() for t in ttcs]
    # the first entry is free; then every decision is held for 4 steps
    assert got == [1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0]


def test_ttc_gate_reset_and_batch():
    gate = TimeToCollisionGate(2.0, MAX_RANGE, 100.0, hysteresis_s=1.0)
    assert gate.step(_ahead([100.0, 100.0]), None).tolist() == [1.0, 1.0]
    gate.reset(torch.tensor([True, False]))
    # 2.5 s: the reset entry stays pilot, the other keeps the guardian (hysteresis)
    assert gate.step(_ahead([250.0, 250.0]), None).tolist() == [0.0, 1.0]
    with pytest.raises(ValueError, match="batch size"):
        gate.step(_ahead([100.0] * 3), None)
    with pytest.raises(ValueError, match="mask"):
        gate.reset(torch.tensor([True, False, True]))
    gate.reset()
    assert gate.step(_ahead([100.0] * 3), None).shape == (3,)
    assert isinstance(gate, Decider)


@pytest.mark.parametrize("kw, name", [
    ({"threshold_s": 0.0}, "threshold_s"), ({"max_range": -1.0}, "max_range"),
    ({"cruise_speed": 0.0}, "cruise_speed"), ({"fov_deg": (0.0, 60.0)}, "fov_deg"),
    ({"rows_frac": 0.0}, "rows_frac"), ({"cols_frac": 2.0}, "cols_frac"),
    ({"hysteresis_s": -0.1}, "hysteresis_s"), ({"min_dwell_s": -1.0}, "min_dwell_s"),
    ({"dt": 0.0}, "dt"), ({"cone_deg": 0.0}, "cone_deg"),
])
def test_ttc_gate_bad_arguments(kw, name):
    args = {"threshold_s": 2.0, "max_range": MAX_RANGE, "cruise_speed": CRUISE, **kw}
    with pytest.raises(ValueError, match=name):
        TimeToCollisionGate(**args)


def test_ttc_gate_bad_inputs():
    gate = TimeToCollisionGate(2.0, MAX_RANGE, CRUISE)
    with pytest.raises(ValueError, match="observation"):
        gate.step(torch.zeros(3, 19, 33), None)
    with pytest.raises(ValueError, match="state"):
        gate.step(torch.zeros(2, 3, 19, 33), torch.zeros(3, 9))


def test_ttc_gate_for_env():
    from guardian_policy.envs.canyon.canyon_run import CanyonRunEnv

    env = CanyonRunEnv(fov_deg=(90.0, 45.0), max_range=600.0, control_rate=10.0)
    gate = TimeToCollisionGate.for_env(env, 2.5, hysteresis_s=0.3)
    assert gate.max_range == 600.0 and gate.fov_deg == (90.0, 45.0)
    assert gate.cruise_speed == env.aircraft.cruise_speed and gate.dt == env.dt
    assert gate.threshold_s == 2.5 and gate.hysteresis_s == 0.3
    env.close()
    with pytest.raises(TypeError, match="env"):
        TimeToCollisionGate.for_env(object(), 2.0)


# ----------------------------------------------------------------------------- random


def _run_random(gate, steps, B):
    obs = torch.zeros(B, 1)
    return torch.stack([gate.step(obs) for _ in range(steps)])  # (T, B)


def _stats(hist, dt):
    """Share of I = 1 and mean length of the completed intervention spells (s)."""
    h = hist.bool()
    rate = h.float().mean().item()
    # spells that start and end inside the record: count their steps
    start = h[1:] & ~h[:-1]
    end = ~h[1:] & h[:-1]
    on_steps = 0
    n = 0
    for b in range(h.shape[1]):
        s = torch.nonzero(start[:, b]).flatten()
        e = torch.nonzero(end[:, b]).flatten()
        e = e[e > s[0]] if len(s) else e[:0]
        k = min(len(s), len(e))
        on_steps += int((e[:k] - s[:k]).sum())
        n += k
    return rate, on_steps / max(n, 1) * dt


def test_random_gate_rate_and_duration_long_run():
    dt = 0.05
    gate = RandomGate(rate=0.2, mean_duration_s=1.0, dt=dt, seed=1)
    hist = _run_random(gate, 200_000, 64)
    rate, dur = _stats(hist, dt)
    assert rate == pytest.approx(0.2, rel=0.03)
    assert dur == pytest.approx(1.0, rel=0.03)


# derandomized: a statistical test must not flake; tolerances are >= 4 standard errors
# (for the slowest chain here, rate 0.05 with 30-step spells).
@settings(max_examples=8, deadline=None, derandomize=True)
@given(rate=st.floats(0.05, 0.6), mean_steps=st.integers(2, 30), seed=st.integers(0, 1000))
def test_random_gate_rate_and_duration(rate, mean_steps, seed):
    dt = 0.1  # rate <= 0.6 < mean_steps / (mean_steps + 1): p_on stays a probability
    gate = RandomGate(rate=rate, mean_duration_s=mean_steps * dt, dt=dt, seed=seed)
    hist = _run_random(gate, 8000, 256)
    got_rate, dur = _stats(hist, dt)
    assert got_rate == pytest.approx(rate, rel=0.05, abs=0.005)
    assert dur == pytest.approx(mean_steps * dt, rel=0.08)


def test_random_gate_reproducible_and_reset():
    a = _run_random(RandomGate(0.3, 0.5, 0.05, seed=7), 500, 8)
    b = _run_random(RandomGate(0.3, 0.5, 0.05, seed=7), 500, 8)
    c = _run_random(RandomGate(0.3, 0.5, 0.05, seed=8), 500, 8)
    assert torch.equal(a, b) and not torch.equal(a, c)
    gate = RandomGate(0.5, 10.0, 0.05, seed=0)
    hist = _run_random(gate, 200, 16)
    assert hist[-1].sum() > 0
    mask = hist[-1].bool()
    gate.reset(mask)
    on = gate._carry["on"]
    assert on[mask].sum() == 0 and torch.equal(on[~mask], hist[-1].bool()[~mask])
    # reset leaves the stream alone: it goes on, not restarting at the seed
    state = gate.generator.get_state()
    gate.reset()
    assert torch.equal(gate.generator.get_state(), state)
    assert not torch.equal(state, RandomGate(0.5, 10.0, 0.05, seed=0).generator.get_state())
    assert gate.step(torch.zeros(16, 3, 2, 2, dtype=torch.float64)).dtype == torch.float64


def test_random_gate_zero_rate():
    assert _run_random(RandomGate(0.0, 1.0, 0.05), 100, 4).sum() == 0


@pytest.mark.parametrize("kw, name", [
    ({"rate": 1.0}, "rate"), ({"rate": -0.1}, "rate"), ({"rate": float("nan")}, "rate"),
    ({"mean_duration_s": 0.0}, "mean_duration_s"), ({"mean_duration_s": 0.01}, "mean_duration_s"),
    ({"dt": 0.0}, "dt"), ({"rate": 0.99, "mean_duration_s": 0.1}, "rate"),
])
def test_random_gate_bad_arguments(kw, name):
    args = {"rate": 0.2, "mean_duration_s": 1.0, "dt": 0.05, **kw}
    with pytest.raises(ValueError, match=name):
        RandomGate(**args)
    with pytest.raises(TypeError, match="seed"):
        RandomGate(0.2, 1.0, 0.05, seed=1.5)


# --------------------------------------------------------------------------- constant


def test_constant_gate():
    gate = ConstantGate(0.75)
    out = gate.step(torch.zeros(5, 3, 4, 4), None)
    torch.testing.assert_close(out, torch.full((5,), 0.75))
    gate.reset(torch.tensor([True, False, True, False, True]))
    assert gate.step(torch.zeros(5, 3, 4, 4), None).tolist() == [0.75] * 5
    with pytest.raises(ValueError, match="value"):
        ConstantGate(-1.0)
    with pytest.raises(ValueError, match="value"):
        ConstantGate(math.inf)


@given(alpha=st.floats(0.0, 0.99), q_g=st.floats(0.01, 100.0), q_h=st.floats(0.01, 100.0),
       u_R=st.floats(-10.0, 10.0), u_G=st.floats(-10.0, 10.0))
def test_blend_to_intervention_gives_the_blend(alpha, q_g, q_h, u_R, u_G):
    I = blend_to_intervention(alpha, q_g, q_h)
    assert I >= 0.0
    u = (q_h * u_R + I * q_g * u_G) / (q_h + I * q_g)
    assert u == pytest.approx((1 - alpha) * u_R + alpha * u_G, rel=1e-9, abs=1e-9)


def test_blend_to_intervention_bad_arguments():
    assert blend_to_intervention(0.5, 1.0) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="alpha"):
        blend_to_intervention(1.0, 1.0)
    with pytest.raises(ValueError, match="alpha"):
        blend_to_intervention(-0.1, 1.0)
    with pytest.raises(ValueError, match="guardian_weight"):
        blend_to_intervention(0.5, 0.0)
    with pytest.raises(ValueError, match="pilot_weight"):
        blend_to_intervention(0.5, 1.0, -1.0)


def test_random_gate_with_one_seed_per_entry_draws_independently_of_its_batch():
    """Split runs must draw what one run draws: entry k's stream depends only on its seed."""
    from guardian_policy.coop.gates import RandomGate

    obs = torch.zeros(3, 3, 19, 33)
    together = RandomGate(0.3, 0.5, dt=0.05, seed=[11, 12, 13])
    alone = RandomGate(0.3, 0.5, dt=0.05, seed=[12])
    a = torch.stack([together.step(obs) for _ in range(400)])
    b = torch.stack([alone.step(obs[:1]) for _ in range(400)])
    assert torch.equal(a[:, 1], b[:, 0])
    assert not torch.equal(a[:, 0], a[:, 1])
    with pytest.raises(ValueError, match="batch size 3"):
        together.step(torch.zeros(2, 3, 19, 33))


# ------------------------------------------------------------------ the carry contract


@pytest.mark.parametrize("make", [
    lambda: TimeToCollisionGate(2.0, MAX_RANGE, 100.0, hysteresis_s=0.5, min_dwell_s=0.2, dt=0.05),
    lambda: RandomGate(0.4, 0.2, dt=0.05, seed=3),
    lambda: ConstantGate(0.5),
])
def test_decide_carries_the_gates_state_as_step_keeps_it(make):
    """decide(observation, state, carry) is step without the gate's own state: the caller
    carries it, at any batch size, and the start is None or zeros."""
    ttcs = [2.2, 1.9, 2.1, 2.45, 2.55, 2.1, 1.95, 1.0, 3.0, 3.0]
    kept, passed = make(), make()
    carry = None
    for t in ttcs:
        obs = _ahead([100.0 * t, 100.0 * t + 40.0])
        I, carry = passed.intervene(obs, None, carry)
        assert set(carry) == set(passed.CARRY_SPEC)
        assert torch.equal(I, kept.step(obs, None))
    # a batch of another size starts fresh, with nothing to reset
    I3, carry3 = passed.intervene(_ahead([150.0] * 3), None, None)
    assert I3.shape == (3,) and all(v.shape == (3,) for v in carry3.values())
    zeros = {k: torch.zeros(3, dtype=d) for k, d in passed.CARRY_SPEC.items()}
    if not isinstance(passed, RandomGate):  # its stream moved on
        assert torch.equal(passed.intervene(_ahead([150.0] * 3), None, zeros)[0], I3)
    if passed.CARRY_SPEC:
        with pytest.raises(ValueError, match=r"must have shape \(3,\)"):
            passed.intervene(_ahead([150.0] * 3), None, carry)


def test_the_switch_and_every_gate_decide_through_one_contract():
    """Each decider answers ``decide(inputs, carry)`` with the decision its own rule gives
    (the gates' ``intervene``, the switch's ``step``) and a reason; each reads only its part
    of the inputs."""
    obs = _ahead([100.0, 300.0, 900.0])
    centers = torch.tensor([[0.5, 0.5], [0.9, 0.1], [float("nan"), float("nan")]])
    inputs = DecisionInputs(observation=obs, pilot_center=centers, guardian_center=torch.full((3, 2), 0.5),
                            pilot_valid=torch.tensor([True, True, False]))
    gates = [TimeToCollisionGate(2.0, MAX_RANGE, 100.0), RandomGate(0.3, 1.0, dt=0.05, seed=[1, 2, 3]),
             ConstantGate(0.25)]
    for gate in gates:
        assert isinstance(gate, Decider)
        twin = type(gate).__new__(type(gate))
        twin.__dict__.update(gate.__dict__)
        carry = None
        for _ in range(3):
            decision = gate.decide(inputs, carry)
            I, carry_twin = twin.intervene(obs, None, carry)
            assert torch.equal(decision.intervention, I) and decision.carry.keys() == carry_twin.keys()
            assert decision.reason.tolist() == [int(SwitchReason.GATE)] * 3
            carry = decision.carry
    switch = InterventionSwitch(SwitchConfig(d_f=0.2))
    assert isinstance(switch, Decider)
    decision = switch.decide(inputs, None)
    out = switch.step(centers, torch.full((3, 2), 0.5), inputs.pilot_valid)
    assert torch.equal(decision.intervention, out.intervention) and torch.equal(decision.reason, out.reason)
    assert decision.intervention.tolist()[:2] == [0.0, 1.0]
    with pytest.raises(ValueError, match="pilot_center and guardian_center"):
        switch.decide(DecisionInputs(observation=obs), None)

"""InterventionSwitch: the paper's rule (text's meaning), hysteresis, dwell, stale attention."""

import math

import pytest
import torch

from guardian_policy.coop import InterventionSwitch, SwitchConfig, SwitchReason
from guardian_policy.coop.decision import initial_carry, restart_carry
from guardian_policy.coop.switch import SWITCH_CARRY_SPEC


def _run(sw, distances, valid=None, ages=None):
    """Feed distances along x (guardian at the origin), carrying the switch's state from
    step to step; returns the decisions per step."""
    out, carry = [], None
    for k, d in enumerate(distances):
        pilot = torch.tensor([[d, 0.0]]) if d is not None else torch.full((1, 2), float("nan"))
        v = None if valid is None else torch.tensor([valid[k]])
        age = None if ages is None else torch.tensor([ages[k]])
        out.append(sw.step(pilot, torch.zeros(1, 2), v, age, carry))
        carry = out[-1].carry
    return out


def test_mismatch_means_intervention():
    sw = InterventionSwitch(SwitchConfig(d_f=0.1))
    pilot = torch.tensor([[0.55, 0.5], [0.5, 0.75], [0.5, 0.5]])
    out = sw.step(pilot, torch.full((3, 2), 0.5))
    assert out.intervention.tolist() == [0.0, 1.0, 0.0]
    torch.testing.assert_close(out.distance, torch.tensor([0.05, 0.25, 0.0]))
    assert out.reason.tolist() == [SwitchReason.MATCH, SwitchReason.MISMATCH, SwitchReason.MATCH]


def test_hysteresis():
    sw = InterventionSwitch(SwitchConfig(d_on=0.2, d_off=0.1))
    ds = [0.15, 0.25, 0.15, 0.12, 0.05, 0.15, 0.21]
    got = [o.intervention.item() for o in _run(sw, ds)]
    # enters above d_on only, leaves below d_off only
    assert got == [0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 1.0]


def test_min_dwell():
    cfg = SwitchConfig(d_f=0.1, min_dwell_s=0.2, dt=0.05)  # 4 steps
    sw = InterventionSwitch(cfg)
    ds = [0.3, 0.0, 0.0, 0.0, 0.0, 0.3, 0.3]
    outs = _run(sw, ds)
    got = [o.intervention.item() for o in outs]
    # switched on at step 0, held for 4 steps (0.2 s) although attention matched again
    assert got == [1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0]
    assert [o.reason.item() for o in outs[1:4]] == [SwitchReason.DWELL] * 3
    # the flip back at step 4 starts a new dwell: the mismatch at 5, 6 is held off too
    assert [o.reason.item() for o in outs[5:7]] == [SwitchReason.DWELL] * 2


def test_stale_attention_holds_then_intervenes():
    cfg = SwitchConfig(d_f=0.1, dt=0.05, max_stale_s=0.15, min_dwell_s=1.0)  # hold 3 steps
    sw = InterventionSwitch(cfg)
    ds = [0.0, None, None, None, None, 0.0]
    outs = _run(sw, ds)
    assert [o.intervention.item() for o in outs] == [0.0, 0.0, 0.0, 0.0, 1.0, 1.0]
    assert [o.reason.item() for o in outs[1:5]] == [SwitchReason.STALE_HOLD] * 3 + [
        SwitchReason.STALE_TIMEOUT]
    assert math.isnan(outs[2].distance.item()) and outs[2].stale.item()
    # the validity flag counts as missing attention too, on finite centers
    sw = InterventionSwitch(cfg)
    outs = _run(sw, [0.0] * 5, valid=[True, False, False, False, False])
    assert [o.intervention.item() for o in outs] == [0.0, 0.0, 0.0, 0.0, 1.0]


def test_a_sample_older_than_max_stale_s_hands_over_at_once():
    # a tracker that stopped streaming: its last sample stays valid and only ages
    cfg = SwitchConfig(d_f=0.1, dt=0.05, max_stale_s=0.2)  # 4 steps of missing attention
    ages = [0.0, 0.1, 0.2, 0.2001, 0.35, math.inf, math.nan, 0.0]
    outs = _run(InterventionSwitch(cfg), [0.0] * len(ages), ages=ages)
    # up to max_stale_s the sample is used as any other; beyond, or of unknown age, never
    assert [o.intervention.item() for o in outs] == [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0]
    assert [o.reason.item() for o in outs[3:7]] == [SwitchReason.STALE_TIMEOUT] * 4
    assert outs[3].stale.item() and math.isnan(outs[3].distance.item())
    assert outs[7].reason.item() == SwitchReason.MATCH and outs[7].distance.item() == 0.0
    # the dwell does not delay it, and the soft form goes to 1 as well
    sw = InterventionSwitch(SwitchConfig(d_f=0.1, dt=0.05, max_stale_s=0.2, min_dwell_s=1.0))
    assert [o.intervention.item() for o in _run(sw, [0.0, 0.0], ages=[0.0, 0.3])] == [0.0, 1.0]
    sw = InterventionSwitch(SwitchConfig(d_f=0.1, dt=0.05, max_stale_s=0.2, mode="soft"))
    assert _run(sw, [0.0, 0.0], ages=[0.0, 0.3])[1].intervention.item() == 1.0


def test_infinite_d_f_hands_over_only_when_the_pilot_does_not_look():
    # the gaze-presence gate: however far apart the centers, only missing attention counts
    cfg = SwitchConfig(d_f=math.inf, dt=0.05, max_stale_s=0.1, min_dwell_s=0.2)  # hold 2 steps
    ds = [0.9, 5.0, None, None, None, None, 0.9, 0.9, 0.9, 0.9]
    outs = _run(InterventionSwitch(cfg), ds)
    assert [o.intervention.item() for o in outs] == [0, 0, 0, 0, 1, 1, 1, 1, 0, 0]
    assert [o.reason.item() for o in outs[:2]] == [SwitchReason.MATCH] * 2
    assert [o.reason.item() for o in outs[2:6]] == [SwitchReason.STALE_HOLD] * 2 + [
        SwitchReason.STALE_TIMEOUT] * 2
    # back with valid attention, the pilot gets control after the dwell, as from a mismatch
    assert [o.reason.item() for o in outs[6:9]] == [SwitchReason.DWELL] * 2 + [SwitchReason.MATCH]
    # an old sample hands over as in the paper's switch, and the soft form is 0 or the stale 1
    ages = [0.0, 0.5, 0.0]
    outs = _run(InterventionSwitch(SwitchConfig(d_f=math.inf, max_stale_s=0.1)), [3.0] * 3, ages=ages)
    assert [o.intervention.item() for o in outs] == [0.0, 1.0, 0.0]
    soft = InterventionSwitch(SwitchConfig(d_f=math.inf, dt=0.05, max_stale_s=0.0, mode="soft"))
    assert [o.intervention.item() for o in _run(soft, [3.0, None])] == [0.0, 1.0]


def test_stale_hold_keeps_the_last_decision_while_attention_is_missing():
    # the distance-only switch: missing or old attention never hands over by itself
    cfg = SwitchConfig(d_f=0.1, dt=0.05, max_stale_s=0.1, stale="hold")  # would time out at step 3
    outs = _run(InterventionSwitch(cfg), [0.0, None, None, None, None, 0.3, None, None, None, 0.0])
    assert [o.intervention.item() for o in outs] == [0, 0, 0, 0, 0, 1, 1, 1, 1, 0]
    assert {o.reason.item() for o in outs if o.stale.item()} == {SwitchReason.STALE_HOLD}
    ages = [0.0, 0.5, math.inf, math.nan, 0.0]
    outs = _run(InterventionSwitch(cfg), [0.0, 0.3, 0.3, 0.3, 0.3], ages=ages)
    # an old sample is not trusted either: its distance does not switch, the decision holds
    assert [o.intervention.item() for o in outs] == [0.0, 0.0, 0.0, 0.0, 1.0]
    assert [o.reason.item() for o in outs[1:4]] == [SwitchReason.STALE_HOLD] * 3
    soft = InterventionSwitch(SwitchConfig(d_f=0.1, tau=0.05, max_stale_s=0.0, mode="soft", stale="hold"))
    got = [o.intervention.item() for o in _run(soft, [0.2, None, None])]
    assert got[1] == got[2] == got[0] == pytest.approx(torch.sigmoid(torch.tensor(2.0)).item())
    # the default is the paper's: hand over
    assert SwitchConfig().stale == "hand_over"


def test_the_state_is_carried_by_the_caller_per_flight():
    sw = InterventionSwitch(SwitchConfig(d_on=0.2, d_off=0.1))
    g = torch.zeros(2, 2)
    first = sw.step(torch.tensor([[0.3, 0.0], [0.3, 0.0]]), g)
    assert set(first.carry) == set(SWITCH_CARRY_SPEC) and first.carry["intervention"].tolist() == [1.0, 1.0]
    # restarting flight 0 alone: it forgets it was intervening, flight 1 keeps the guardian
    carry = restart_carry(first.carry, torch.tensor([True, False]))
    out = sw.step(torch.tensor([[0.15, 0.0], [0.15, 0.0]]), g, carry=carry)
    assert out.intervention.tolist() == [0.0, 1.0]
    # no carry is the start, as zeros are: any batch size, nothing to reset
    out = sw.step(torch.tensor([[0.15, 0.0]] * 3), torch.zeros(3, 2))
    assert out.intervention.tolist() == [0.0] * 3
    again = sw.step(torch.tensor([[0.15, 0.0]] * 3), torch.zeros(3, 2), carry=initial_carry(SWITCH_CARRY_SPEC, 3))
    assert all(torch.equal(a, b) for a, b in zip(out[:4], again[:4], strict=True))
    # the switch keeps nothing: the same step from the same carry decides the same
    assert sw.step(torch.tensor([[0.15, 0.0], [0.15, 0.0]]), g, carry=carry).intervention.tolist() == [0.0, 1.0]


def test_soft_form_and_gradient():
    cfg = SwitchConfig(d_f=0.1, tau=0.05, mode="soft")
    sw = InterventionSwitch(cfg)
    pilot = torch.tensor([[0.3, 0.4], [0.1, 0.0]], dtype=torch.float64, requires_grad=True)
    guard = torch.zeros(2, 2, dtype=torch.float64)
    out = sw.step(pilot, guard)
    d = torch.tensor([0.5, 0.1], dtype=torch.float64)
    torch.testing.assert_close(out.intervention.detach(), torch.sigmoid((d - 0.1) / 0.05))
    out.intervention.sum().backward()
    s = torch.sigmoid((d - 0.1) / 0.05)
    expect = (s * (1 - s) / 0.05).unsqueeze(-1) * pilot.detach() / d.unsqueeze(-1)
    torch.testing.assert_close(pilot.grad, expect)
    assert torch.autograd.gradcheck(lambda p: InterventionSwitch(cfg).step(p, guard).intervention,
                                    (pilot.detach().clone().requires_grad_(),))


@pytest.mark.parametrize("kwargs, match", [
    (dict(d_on=0.1, d_off=0.2), "d_off"),
    (dict(dt=0.0), "dt"),
    (dict(tau=-1.0), "tau"),
    (dict(mode="fuzzy"), "mode"),
    (dict(max_stale_s=-0.1), "max_stale_s"),
    (dict(max_stale_s=math.inf), "max_stale_s must be finite. Got inf"),
    (dict(d_f=math.nan), "d_f must be a number. Got NaN"),
    (dict(dt=math.inf), "dt must be finite"),
    (dict(min_dwell_s=math.inf), "min_dwell_s must be finite"),
    (dict(stale="drop"), "stale must be one of 'hand_over', 'hold'. Got 'drop'"),
    (dict(d_f=math.inf, d_off=math.inf, d_on=0.2), "d_off must be <= d_on"),
])
def test_bad_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SwitchConfig(**kwargs)


@pytest.mark.parametrize("field, value", [
    (field, value)
    for field in ("d_f", "d_on", "d_off", "min_dwell_s", "dt", "max_stale_s", "tau")
    for value in ("0.4", True, None, [0.4])
    if not (value is None and field in ("d_on", "d_off"))  # None there means "as d_f"
])
def test_config_numbers_must_be_numbers(field, value):
    with pytest.raises(TypeError, match=f"{field} must be a real number. Got"):
        SwitchConfig(**{field: value})


def test_bad_step_arguments():
    sw = InterventionSwitch()
    with pytest.raises(ValueError, match="pilot_center"):
        sw.step(torch.zeros(2, 3), torch.zeros(2, 2))
    with pytest.raises(ValueError, match="guardian_center"):
        sw.step(torch.zeros(2, 2), torch.full((2, 2), float("nan")))
    with pytest.raises(ValueError, match="pilot_valid"):
        sw.step(torch.zeros(2, 2), torch.zeros(2, 2), torch.ones(2, dtype=torch.int64))
    with pytest.raises(ValueError, match=r"pilot_age must have shape \(2,\)"):
        sw.step(torch.zeros(2, 2), torch.zeros(2, 2), None, torch.zeros(3))
    with pytest.raises(TypeError, match="pilot_age must have a floating dtype"):
        sw.step(torch.zeros(2, 2), torch.zeros(2, 2), None, torch.zeros(2, dtype=torch.int64))
    with pytest.raises(TypeError, match="config"):
        InterventionSwitch({"d_f": 0.1})
    carry = sw.step(torch.zeros(2, 2), torch.zeros(2, 2)).carry
    with pytest.raises(ValueError, match=r"carry\['intervention'\] must have shape \(3,\)"):
        sw.step(torch.zeros(3, 2), torch.zeros(3, 2), carry=carry)
    with pytest.raises(ValueError, match="carry must be a dict with"):
        sw.step(torch.zeros(2, 2), torch.zeros(2, 2), carry={"intervention": carry["intervention"]})

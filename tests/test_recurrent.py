"""CfC / LSTM heads: sequential steps equal the recurrent pass, resets, primer, elapsed time."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.modules import set_recurrent_mode

from guardian_policy.policies import CfCModule, GuardianConfig, GuardianPolicy, LSTMCellModule

HEADS = [
    ("cfc", lambda: CfCModule(6, 12, in_keys=["embed", "recurrent_state"])),
    ("cfc_no_gate", lambda: CfCModule(6, 12, mode="no_gate", in_keys=["embed", "recurrent_state"])),
    ("cfc_pure", lambda: CfCModule(6, 12, mode="pure", in_keys=["embed", "recurrent_state"])),
    ("cfc_ncp", lambda: CfCModule(6, 16, ncp_output_size=3, in_keys=["embed", "recurrent_state"])),
    ("lstm", lambda: LSTMCellModule(6, 12, in_keys=["embed", "recurrent_state"])),
]


def _sequence(batch=3, steps=9, reset_at=4):
    torch.manual_seed(0)
    is_init = torch.zeros(batch, steps, 1, dtype=torch.bool)
    is_init[:, 0] = True
    is_init[1, reset_at] = True  # a new episode starts mid-sequence for one element
    dt = 0.05 + 0.1 * torch.rand(batch, steps, 1)
    return TensorDict({"embed": torch.randn(batch, steps, 6), "is_init": is_init, "dt": dt}, [batch, steps])


def _step_by_step(module, seq):
    batch, steps = seq.batch_size
    state = None
    outs, states = [], []
    for t in range(steps):
        td = seq[:, t].clone()
        if state is not None:
            td["recurrent_state"] = state
        module(td)
        state = td["next", "recurrent_state"]
        outs.append(td["features"])
        states.append(state)
    return torch.stack(outs, 1), torch.stack(states, 1)


@pytest.mark.parametrize("name,make", HEADS, ids=[h[0] for h in HEADS])
def test_sequential_equals_recurrent_with_mid_sequence_reset(name, make):
    module = make()
    seq = _sequence()
    y_seq, s_seq = _step_by_step(module, seq)
    with set_recurrent_mode(True):
        out = module(seq.clone())
    torch.testing.assert_close(out["features"], y_seq, atol=1e-5, rtol=0)
    torch.testing.assert_close(out["next", "recurrent_state"], s_seq, atol=1e-5, rtol=0)
    # after the reset, element 1 behaves like a fresh episode started at step 4
    fresh = seq[1:2, 4:].clone()
    fresh["is_init"][:, 0] = True
    with set_recurrent_mode(True):
        y_fresh = module(fresh)["features"]
    torch.testing.assert_close(out["features"][1:2, 4:], y_fresh, atol=1e-5, rtol=0)


@pytest.mark.parametrize("name,make", HEADS, ids=[h[0] for h in HEADS])
def test_primer_matches_state(name, make):
    module = make()
    primer = module.make_tensordict_primer()
    spec = primer.primers["recurrent_state"]
    td = _sequence()[:, 0]
    module(td)
    assert spec.shape == td["next", "recurrent_state"].shape[-1:]


@pytest.mark.parametrize("mode", ["default", "no_gate", "pure"])
def test_elapsed_time_reaches_the_cfc_gate(mode):
    module = CfCModule(6, 12, mode=mode, in_keys=["embed", "recurrent_state"])
    seq = _sequence(reset_at=0)
    with set_recurrent_mode(True):
        a = module(seq.clone())["features"]
        slow = seq.clone()
        slow["dt"] = slow["dt"] * 4
        b = module(slow)["features"]
    assert (a - b).abs().max() > 1e-3


def test_lstm_ignores_elapsed_time():
    module = LSTMCellModule(6, 12, in_keys=["embed", "recurrent_state"])
    seq = _sequence()
    with set_recurrent_mode(True):
        a = module(seq.clone())["features"]
        slow = seq.clone()
        slow["dt"] = slow["dt"] * 4
        torch.testing.assert_close(module(slow)["features"], a)


@pytest.mark.parametrize("head", ["cfc", "lstm"])
def test_guardian_policy_sequential_equals_recurrent(head):
    torch.manual_seed(0)
    policy = GuardianPolicy(GuardianConfig(head=head, hidden_size=10))
    obs = torch.rand(2, 6, 3, 19, 33)
    is_init = torch.zeros(2, 6, 1, dtype=torch.bool)
    is_init[:, 0] = True
    is_init[0, 3] = True
    seq = TensorDict({"observation": obs, "is_init": is_init}, [2, 6])
    with set_recurrent_mode(True):
        out = policy(seq.clone())
    state = None
    for t in range(6):
        td = seq[:, t].clone()
        if state is not None:
            td["recurrent_state"] = state
        policy(td)
        state = td["next", "recurrent_state"]
        torch.testing.assert_close(td["action"], out["action"][:, t], atol=1e-5, rtol=0)
        torch.testing.assert_close(td["saliency"], out["saliency"][:, t], atol=1e-5, rtol=0)
        torch.testing.assert_close(td["attention_center"], out["attention_center"][:, t], atol=1e-5, rtol=0)


def test_actions_stay_within_bounds():
    policy = GuardianPolicy(GuardianConfig(action_low=[-0.5, 0.0], action_high=[0.5, 2.0]))
    with torch.no_grad():
        policy.action_head.weight.mul_(1000.0)  # saturate the tanh
    out = policy(TensorDict({"observation": torch.rand(64, 3, 19, 33)}, [64]))
    a = out["action"]
    assert (a[:, 0] >= -0.5).all() and (a[:, 0] <= 0.5).all()
    assert (a[:, 1] >= 0.0).all() and (a[:, 1] <= 2.0).all()

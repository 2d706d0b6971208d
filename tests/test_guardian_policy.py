"""GuardianPolicy persistence and input validation."""

import json
import pickle

import pytest
import torch
from tensordict import TensorDict
from torchrl.modules import set_recurrent_mode

from guardian_policy.policies import GuardianConfig, GuardianPolicy


@pytest.mark.parametrize(
    "config",
    [
        GuardianConfig(),
        GuardianConfig(head="lstm", hidden_size=16),
        GuardianConfig(cfc_mode="pure", ncp_output_size=4, hidden_size=19),
        GuardianConfig(preset="drone", image_shape=(3, 72, 128), action_dim=4,
                       action_low=[-1] * 4, action_high=[1] * 4),
    ],
    ids=["cfc", "lstm", "ncp", "drone"],
)
def test_save_then_load_reproduces_outputs_exactly(tmp_path, config):
    torch.manual_seed(0)
    policy = GuardianPolicy(config)
    obs = torch.rand(3, *config.image_shape)
    a = policy(TensorDict({"observation": obs}, [3]))
    policy.save_pretrained(tmp_path / "p")
    assert json.loads((tmp_path / "p" / "config.json").read_text())["type"] == "guardian"
    loaded = GuardianPolicy.from_pretrained(tmp_path / "p")
    b = loaded(TensorDict({"observation": obs}, [3]))
    for key in ("action", "saliency", "attention_center", ("next", "recurrent_state")):
        assert torch.equal(a[key], b[key]), key
    assert loaded.config == policy.config


def test_pickle_checkpoints_are_refused(tmp_path):
    policy = GuardianPolicy(GuardianConfig())
    torch.save(policy.state_dict(), tmp_path / "model.pt")
    with pytest.raises(ValueError, match="arbitrary code"):
        GuardianPolicy.from_pretrained(tmp_path / "model.pt")
    folder = tmp_path / "old"
    folder.mkdir()
    (folder / "config.json").write_text(json.dumps(GuardianConfig().to_dict()))
    (folder / "pytorch_model.bin").write_bytes(pickle.dumps({"x": 1}))
    with pytest.raises(FileNotFoundError, match="arbitrary code"):
        GuardianPolicy.from_pretrained(folder)


def test_unknown_name_lists_what_exists():
    with pytest.raises(FileNotFoundError, match="shipped policy name"):
        GuardianPolicy.from_pretrained("no_such_policy")


def _td(obs, batch=None):
    return TensorDict({"observation": obs}, [obs.shape[0]] if batch is None else batch)


@pytest.mark.parametrize(
    "obs,match",
    [
        (torch.rand(2, 1, 19, 33), r"observation must have shape \(\.\.\., 3, 19, 33\)"),
        (torch.rand(2, 3, 20, 33), r"Got shape \(2, 3, 20, 33\)"),
        (torch.rand(2, 19, 33), "observation must have 4 dimensions"),
        (torch.full((2, 3, 19, 33), float("nan")), "observation must be finite"),
        (torch.full((2, 3, 19, 33), 3.0), r"observation must lie in \[0, 1\]"),
        (torch.rand(0, 3, 19, 33), "observation must not be empty"),
    ],
    ids=["channels", "height", "rank", "nan", "range", "empty"],
)
def test_bad_observations_raise_value_error(obs, match):
    policy = GuardianPolicy(GuardianConfig())
    with pytest.raises(ValueError, match=match):
        policy(_td(obs))


def test_wrong_dtype_raises_type_error():
    policy = GuardianPolicy(GuardianConfig())
    with pytest.raises(TypeError, match="observation must have a floating dtype"):
        policy(_td(torch.zeros(2, 3, 19, 33, dtype=torch.uint8)))


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"head": "gru"}, "head must be one of"),
        ({"preset": "jet"}, "preset must be one of"),
        ({"cfc_mode": "fast"}, "cfc_mode must be one of"),
        ({"action_low": [1.0, 0.0]}, "action_low must be below"),
        ({"action_dim": 3}, "action_dim=3"),
        ({"image_shape": (3, 4, 4)}, "reduce image_shape"),
        ({"head": "lstm", "ncp_output_size": 2}, "ncp_output_size needs head='cfc'"),
    ],
)
def test_bad_config_names_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GuardianPolicy(GuardianConfig(**kwargs))


def test_unbatched_observation_works():
    policy = GuardianPolicy(GuardianConfig())
    out = policy(TensorDict({"observation": torch.rand(3, 19, 33)}, []))
    assert out["action"].shape == (2,) and out["saliency"].shape == (19, 33)


def test_state_entries_reach_the_head_and_recurrent_mode_matches_sequential():
    """With ``state_indices`` the chosen instrument entries change the action, the others do
    not, and a sequence run step by step equals the recurrent-mode unroll."""
    torch.manual_seed(0)
    policy = GuardianPolicy(GuardianConfig(state_indices=[0, 2]), write_saliency=False).eval()
    obs = torch.rand(2, 5, 3, 19, 33)
    vec = torch.randn(2, 5, 9)
    with torch.no_grad(), set_recurrent_mode(True):
        seq = policy(TensorDict({"observation": obs, "state": vec}, [2, 5]))["action"]
    with torch.no_grad():
        steps, state = [], None
        for t in range(5):
            td = TensorDict({"observation": obs[:, t], "state": vec[:, t]}, [2])
            if state is not None:
                td["recurrent_state"] = state
            policy(td)
            steps.append(td["action"])
            state = td["next", "recurrent_state"]
        torch.testing.assert_close(torch.stack(steps, 1), seq, atol=1e-5, rtol=1e-5)
        unused = vec.clone()
        unused[..., 1] += 5.0  # index 1 is not read
        used = vec.clone()
        used[..., 2] += 5.0
        a = policy.run(obs, proprio=vec)[0]
        torch.testing.assert_close(policy.run(obs, proprio=unused)[0], a)
        assert not torch.allclose(policy.run(obs, proprio=used)[0], a)


@pytest.mark.parametrize("vec, match", [(None, "state"), (torch.zeros(1, 2), "more than 2"),
                                        (torch.full((1, 9), float("nan")), "finite")])
def test_missing_or_bad_state_vector_is_a_clear_error(vec, match):
    policy = GuardianPolicy(GuardianConfig(state_indices=[0, 2]))
    td = TensorDict({"observation": torch.rand(1, 3, 19, 33)}, [1])
    if vec is not None:
        td["state"] = vec
    with pytest.raises((KeyError, ValueError), match=match):
        policy(td)


def test_recurrent_state_under_its_own_key_flies_as_under_the_default():
    torch.manual_seed(0)
    policy = GuardianPolicy(GuardianConfig(hidden_size=8)).eval()
    obs = torch.rand(3, 4, 3, 19, 33)

    def fly(key):
        out, td = [], TensorDict({}, [4])
        for t in range(3):
            td.set("observation", obs[t])
            policy(td)
            out.append(td["action"].clone())
            td = td.select().set(key, td["next", key])
        return torch.stack(out)

    default = fly("recurrent_state")
    policy.recurrent_state_key = ("pilot", "state")
    assert policy.in_keys[1] == ("pilot", "state") and policy.out_keys[-1] == ("next", "pilot", "state")
    assert torch.equal(fly(("pilot", "state")), default)
    assert list(policy.make_tensordict_primer().primers.keys(True, True)) == [("pilot", "state")]
    for bad in ("", "observation", ("a", 1)):
        with pytest.raises(ValueError, match="recurrent_state_key"):
            policy.recurrent_state_key = bad

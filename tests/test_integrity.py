"""Damaged or hostile files fail with errors that name them: saved policies (checksum,
finite weights, typed config), training checkpoints and exports, env ids that would import a
module, and pool workers that must die with a killed run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from guardian_policy.policies import GuardianConfig, GuardianPolicy
from guardian_policy.policies import modeling_guardian as mg
from guardian_policy.utils.files import file_sha256

SMALL = {"hidden_size": 8, "cfc_backbone_units": 8}


@pytest.fixture()
def saved(tmp_path) -> Path:
    torch.manual_seed(0)
    return GuardianPolicy(GuardianConfig(**SMALL)).save_pretrained(tmp_path / "p")


def _edit_config(folder: Path, **fields) -> None:
    data = json.loads((folder / "config.json").read_text())
    data.update(fields)
    (folder / "config.json").write_text(json.dumps(data, indent=2))


# ---------------------------------------------------------------- weights: checksum, finite, parseable

def test_save_records_the_weights_checksum_and_every_shipped_policy_matches_its_own():
    for name in mg.available_pretrained():
        folder = mg.PRETRAINED_DIR / name
        config = json.loads((folder / "config.json").read_text())
        assert config[mg.CHECKSUM_FIELD] == file_sha256(folder / "model.safetensors"), name
        GuardianPolicy.from_pretrained(name)


def test_one_flipped_weight_byte_is_refused_naming_the_file_unless_verification_is_skipped(saved):
    weights = saved / "model.safetensors"
    data = bytearray(weights.read_bytes())
    data[-3] ^= 0x01  # a low bit of the last weight: the file still parses
    weights.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=rf"{weights}.*weights_sha256.*verify_weights=False"):
        GuardianPolicy.from_pretrained(saved)
    GuardianPolicy.from_pretrained(saved, verify_weights=False)
    data = json.loads((saved / "config.json").read_text())
    del data[mg.CHECKSUM_FIELD]
    (saved / "config.json").write_text(json.dumps(data))
    GuardianPolicy.from_pretrained(saved)


def test_nan_weights_are_refused_naming_the_file_and_the_tensor(tmp_path):
    policy = GuardianPolicy(GuardianConfig(**SMALL))
    with torch.no_grad():
        policy.action_head.weight[0, 0] = float("nan")
    folder = policy.save_pretrained(tmp_path / "nan")  # a consistent checksum: the NaN itself is refused
    with pytest.raises(ValueError, match=r"model\.safetensors: tensor 'action_head\.weight' must be finite"):
        GuardianPolicy.from_pretrained(folder)


@pytest.mark.parametrize("cut", [0, 7, 200], ids=["empty", "header", "data"])
def test_truncated_weights_are_a_value_error_naming_the_file(saved, cut):
    weights = saved / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:cut])
    with pytest.raises(ValueError, match=rf"{weights} is not a readable safetensors file"):
        GuardianPolicy.from_pretrained(saved, verify_weights=False)
    with pytest.raises(ValueError, match="weights_sha256"):
        GuardianPolicy.from_pretrained(saved)


def test_weights_of_another_architecture_name_the_file(saved, tmp_path):
    other = GuardianPolicy(GuardianConfig(hidden_size=4, cfc_backbone_units=8)).save_pretrained(tmp_path / "o")
    (saved / "model.safetensors").write_bytes((other / "model.safetensors").read_bytes())
    with pytest.raises(ValueError, match=r"model\.safetensors does not fit the architecture"):
        GuardianPolicy.from_pretrained(saved, verify_weights=False)


# ---------------------------------------------------------------- config.json: JSON, types, finite

@pytest.mark.parametrize(
    ("fields", "error", "match"),
    [
        ({"hidden_size": "32"}, TypeError, r"hidden_size must be an int\. Got '32' \(str\)"),
        ({"hidden_size": 32.0}, TypeError, r"hidden_size must be an int\. Got 32\.0"),
        ({"action_low": [float("nan"), -1.0]}, ValueError, r"action_low must be finite\. Got \[nan"),
        ({"fps": float("inf")}, ValueError, r"fps must be finite"),
        ({"image_shape": [3, "19", 33]}, TypeError, r"image_shape must be a list of ints"),
        ({"preset": 1}, TypeError, r"preset must be a string"),
        ({"vbp_normalize_layers": 0}, TypeError, r"vbp_normalize_layers must be a bool"),
        ({"conv_layers": [[16, 5, "1"]]}, TypeError, r"conv_layers must be a list of lists of ints"),
        ({mg.CHECKSUM_FIELD: "abc"}, ValueError, r"weights_sha256 must be 64 lowercase hex digits"),
    ],
)
def test_a_bad_config_field_names_the_file_the_field_and_the_value(saved, fields, error, match):
    _edit_config(saved, **fields)
    with pytest.raises(error, match=rf"{saved / 'config.json'}: .*{match}"):
        GuardianPolicy.from_pretrained(saved)


def test_a_config_that_is_not_json_names_the_file_and_the_place(saved):
    (saved / "config.json").write_text('{"hidden_size": 8,,}')
    with pytest.raises(ValueError, match=rf"{saved / 'config.json'} must be valid JSON.*line 1, column 19"):
        GuardianPolicy.from_pretrained(saved)
    (saved / "config.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="must hold a JSON object. Got a array"):
        GuardianPolicy.from_pretrained(saved)


# ---------------------------------------------------------------- forward inputs

def test_float64_observations_fly_as_float32_and_a_wrong_recurrent_state_names_its_shape():
    torch.manual_seed(0)
    policy = GuardianPolicy(GuardianConfig(**SMALL))
    obs = torch.rand(4, 3, 19, 33, dtype=torch.float64)
    a = policy(TensorDict({"observation": obs}, [4]))
    b = policy(TensorDict({"observation": obs.float()}, [4]))
    assert a["action"].dtype == torch.float32 and torch.equal(a["action"], b["action"])
    state = torch.zeros(4, 8, dtype=torch.float64)
    c = policy(TensorDict({"observation": obs, "recurrent_state": state, "dt": torch.full((4, 1), 0.05,
                                                                                          dtype=torch.float64)}, [4]))
    assert torch.equal(c["action"], b["action"])
    with pytest.raises(ValueError, match=r"recurrent_state must have shape \(\*batch, S\) = \(4, 8\).*Got \(4, 7\)"):
        policy(TensorDict({"observation": obs, "recurrent_state": torch.zeros(4, 7)}, [4]))
    with pytest.raises(ValueError, match="recurrent_state must be finite"):
        policy(TensorDict({"observation": obs, "recurrent_state": torch.full((4, 8), float("nan"))}, [4]))


# ---------------------------------------------------------------- names and pointers that leave their folder

def test_a_shipped_name_with_dot_dot_does_not_leave_the_pretrained_folder(tmp_path, monkeypatch):
    package = tmp_path / "pkg"
    GuardianPolicy(GuardianConfig(**SMALL)).save_pretrained(package / "pretrained" / "mine")
    GuardianPolicy(GuardianConfig(**SMALL)).save_pretrained(package / "outside")
    monkeypatch.setattr(mg, "PRETRAINED_DIR", package / "pretrained")
    (tmp_path / "cwd").mkdir()
    monkeypatch.chdir(tmp_path / "cwd")
    GuardianPolicy.from_pretrained("mine")
    with pytest.raises(FileNotFoundError, match="shipped policy name"):
        GuardianPolicy.from_pretrained("../outside")


@pytest.mark.parametrize(("text", "match"), [
    ("{not json", r"best\.json must be valid JSON"),
    ('{"path": "../../elsewhere"}', r"best\.json: path must be a checkpoint folder's name"),
    ('{"step": 3}', r"best\.json: path must be"),
])
def test_a_corrupt_best_json_names_the_file(tmp_path, text, match):
    from guardian_policy.training.checkpoint import read_pointer

    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "best.json").write_text(text)
    with pytest.raises(ValueError, match=match):
        GuardianPolicy.from_pretrained(run)
    with pytest.raises(ValueError, match=match):
        read_pointer(run, "best")


@pytest.fixture()
def checkpointed(tmp_path):
    """A run folder with one checkpoint (step 5), marked best, and its policy and optimizer."""
    from guardian_policy.training.checkpoint import mark_best, save_checkpoint

    policy = GuardianPolicy(GuardianConfig(**SMALL))
    opt = torch.optim.Adam(policy.parameters())
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 1.0)
    run = tmp_path / "run"
    folder = save_checkpoint(run, 5, policy, opt, sched, "steps: 5\n")
    mark_best(run, folder, {"step": 5, "risk": 0.0})
    (run / "metrics.jsonl").write_text(json.dumps({"kind": "eval", "step": 5}) + "\n")
    return run, folder, policy, opt, sched


def test_damaged_checkpoint_files_name_themselves(checkpointed):
    from guardian_policy.training.checkpoint import load_checkpoint

    run, folder, policy, opt, sched = checkpointed
    assert load_checkpoint(folder, policy, opt, sched)[0] == 5
    state = folder / "training_state.pt"
    state.write_bytes(state.read_bytes()[:100])
    with pytest.raises(ValueError, match=rf"{state} is not a readable training state"):
        load_checkpoint(folder, policy, opt, sched)
    weights = folder / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:-1] + b"\x00")
    with pytest.raises(ValueError, match=rf"{weights} does not match the weights_sha256"):
        load_checkpoint(folder, policy, opt, sched)


def test_export_names_a_corrupt_run_file_and_refuses_damaged_weights(checkpointed, tmp_path):
    from guardian_policy.training.export import export_pretrained

    run, folder, *_ = checkpointed
    out = export_pretrained(run, "ok", destination=tmp_path / "shipped")
    assert json.loads((out / "config.json").read_text())[mg.CHECKSUM_FIELD] == file_sha256(out / "model.safetensors")
    (run / "metrics.jsonl").write_text('{"kind": "eval", "step": 5}\n{"kind": \n')
    with pytest.raises(ValueError, match=rf"{run / 'metrics.jsonl'} line 2 must be valid JSON"):
        export_pretrained(run, "x", destination=tmp_path / "shipped")
    (run / "final_metrics.json").write_text("{")
    with pytest.raises(ValueError, match=r"final_metrics\.json must be valid JSON"):
        export_pretrained(run, "x", destination=tmp_path / "shipped")
    _edit_config(folder, hidden_size="8")
    with pytest.raises(TypeError, match=r"config\.json: hidden_size must be an int"):
        export_pretrained(run, "x", destination=tmp_path / "shipped")


# ---------------------------------------------------------------- env ids

def test_an_env_id_naming_a_module_imports_it_only_when_the_user_trusts_it(tmp_path, monkeypatch):
    from guardian_policy.training.evaluation import make_eval_env
    from guardian_policy.utils.env_ids import ENV_MODULES_VAR, check_env_id

    marker = tmp_path / "imported"
    (tmp_path / "side_effect_env.py").write_text(f"open({str(marker)!r}, 'w').write('ran')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delenv(ENV_MODULES_VAR, raising=False)
    with pytest.raises(ValueError, match=rf"'side_effect_env'.*{ENV_MODULES_VAR}=side_effect_env"):
        make_eval_env("side_effect_env:Nothing-v0")
    assert not marker.exists()
    with pytest.raises(ValueError, match="must be a registered gymnasium id"):
        make_eval_env("guardian_policy/CanyonRn-v0")
    assert check_env_id("guardian_policy.recording.toy:guardian_policy/ToyImage-v0")
    assert check_env_id("other:X-v0", allow_modules=["other"])
    monkeypatch.setenv(ENV_MODULES_VAR, "unrelated, side_effect_env")
    with pytest.raises(Exception):  # noqa: B017  (gymnasium's own error: the id is not registered)
        make_eval_env("side_effect_env:Nothing-v0")
    assert marker.read_text() == "ran"


def test_the_experiment_makes_only_registered_envs():
    from guardian_policy.experiment.config import ExperimentConfig
    from guardian_policy.experiment.runner import make_env

    cfg = ExperimentConfig()
    cfg.env_id = "os:Env-v0"  # past the config's own check, as a user-registered EnvSpec could be
    with pytest.raises(ValueError, match="names the module 'os'"):
        make_env(cfg)


def test_a_recording_or_replay_makes_only_trusted_envs():
    from guardian_policy.recording.config import EnvConfig
    from guardian_policy.recording.recorder import make_env
    from guardian_policy.recording.toy import TOY_ID

    with pytest.raises(ValueError, match="env.id 'os:Env-v0' names the module 'os'"):
        make_env(EnvConfig(id="os:Env-v0"))
    make_env(EnvConfig(id=TOY_ID)).close()  # the package's own module:id is trusted


# ---------------------------------------------------------------- pool workers die with their parent

PARENT = textwrap.dedent("""
    import sys, time
    from guardian_policy.experiment.run import worker_pool
    if __name__ == "__main__":
        pool = worker_pool(1)
        pool.map(time.sleep, [0.0])  # the worker started and initialized
        pool.map_async(time.sleep, [60.0])  # then busy, as with a long cell
        open(sys.argv[1], "w").write(" ".join(str(p.pid) for p in pool._pool))
        time.sleep(120)
""")


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")  # a zombie has exited, waiting only to be reaped


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_pool_workers_die_when_the_experiment_is_killed(tmp_path):
    pids_file = tmp_path / "pids"
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    parent = subprocess.Popen([sys.executable, str(script), str(pids_file)], env=env)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while not (pids_file.is_file() and pids_file.read_text()):
            assert parent.poll() is None and time.monotonic() < deadline, "the parent did not start its pool"
            time.sleep(0.2)
        workers = [int(p) for p in pids_file.read_text().split()]
        assert len(workers) == 1 and all(_alive(p) for p in workers)
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
        deadline = time.monotonic() + 15
        while any(_alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(p) for p in workers), "a worker outlived its killed parent"
    finally:
        if parent.poll() is None:
            parent.kill()
        for pid in workers:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


def test_a_commands_json_is_written_whole_or_not_at_all(tmp_path, monkeypatch):
    """``--json`` outputs go through one writer: a replace after a synced temporary file, so a
    kill mid-write leaves the previous file (here: the write fails after the temporary file)."""
    import json
    import os

    from guardian_policy.utils.files import write_json

    path = tmp_path / "out.json"
    write_json(path, {"a": 1, "when": tmp_path}, default=str)
    assert json.loads(path.read_text()) == {"a": 1, "when": str(tmp_path)}

    def no_replace(src, dst):
        raise OSError("killed")

    monkeypatch.setattr(os, "replace", no_replace)
    with pytest.raises(OSError, match="killed"):
        write_json(path, {"a": 2})
    assert json.loads(path.read_text())["a"] == 1

"""The README's examples run as written: the Python ones (they load the shipped guardian)
and the LeRobot commands (shrunk to a few training steps and two short flights)."""

import importlib.metadata
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from guardian_policy.policies import available_pretrained

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
BIN = Path(sys.executable).parent
PLUGIN = "lerobot_policy_guardian"


def python_example(section: str = "Python example") -> str:
    """The code of the first python block under the README's ``## {section}``, as the README
    shows it (tests/test_wheel.py runs the Python example against an installed wheel too)."""
    pattern = rf"^## {re.escape(section)}\n(?:(?!^## ).)*?```python\n(.*?)^```"
    block = re.search(pattern, README.read_text(), re.S | re.M)
    assert block is not None, f"README.md has no python block under '## {section}'"
    return block.group(1)


def check_example_output(out: str) -> None:
    """The example's last line: the intervention in [0, 1] and the applied action."""
    intervention, action = out.strip().splitlines()[-1].split(" ", 1)
    assert 0.0 <= float(intervention) <= 1.0 and "[" in action


@pytest.mark.skipif("canyon_cfc" not in available_pretrained(), reason="canyon_cfc is not shipped")
def test_readme_python_example_runs(capsys):
    exec(compile(python_example(), "README.md", "exec"), {})
    check_example_output(capsys.readouterr().out)


@pytest.mark.skipif("canyon_cfc" not in available_pretrained(), reason="canyon_cfc is not shipped")
def test_readme_torchrl_example_runs():
    scope: dict = {}
    exec(compile(python_example("With TorchRL"), "README.md", "exec"), scope)
    td = scope["td"]
    assert td.batch_size[0] == 200 or bool(td["next", "done"].any())
    assert ("next", "recurrent_state") in td.keys(True)


def test_readme_own_env_example_registers_a_record(capsys):
    from guardian_policy.envs import registered_envs

    exec(compile(python_example("Your own env"), "README.md", "exec"), {})
    assert capsys.readouterr().out.strip() == "Hover"
    assert registered_envs()["my_lab/Hover-v0"].action_names == ("thrust", "yaw")


def shell_commands(section: str) -> list[list[str]]:
    """The commands of the first bash block under ``## {section}``, continuation lines
    joined, ``export`` lines left out (the test sets its own environment)."""
    pattern = rf"^## {re.escape(section)}\n(?:(?!^## ).)*?```bash\n(.*?)^```"
    block = re.search(pattern, README.read_text(), re.S | re.M)
    assert block is not None, f"README.md has no bash block under '## {section}'"
    lines = block.group(1).replace("\\\n", " ").splitlines()
    return [shlex.split(line) for line in lines if line.strip() and not line.startswith("export ")]


def shrink(argv: list[str], overrides: dict[str, str]) -> list[str]:
    """``argv`` with each ``--name=value`` of ``overrides`` replaced (or appended)."""
    out = [a for a in argv if a.split("=", 1)[0] not in overrides]
    return out + [f"{k}={v}" for k, v in overrides.items()]


def plugin_environment(site: Path) -> dict[str, str]:
    """The subprocesses' environment, offline, with the plugin distribution installed.

    LeRobot discovers the plugin as an installed distribution named
    ``lerobot_policy_guardian``; where ``plugins/lerobot_policy_guardian`` is not installed in
    this venv, it is installed for the subprocesses as an editable install does (its
    metadata plus its source folder on the path)."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1", "WANDB_MODE": "disabled",
           "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa", "SDL_VIDEODRIVER": "dummy"}
    try:
        importlib.metadata.distribution(PLUGIN)
        return env
    except importlib.metadata.PackageNotFoundError:
        pass
    info = site / f"{PLUGIN}-0.1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {PLUGIN}\nVersion: 0.1.0\n")
    paths = [str(site), str(REPO / "plugins" / PLUGIN), env.get("PYTHONPATH", "")]
    env["PYTHONPATH"] = os.pathsep.join(p for p in paths if p)
    return env


@pytest.mark.slow
def test_readme_lerobot_commands_train_then_eval(tmp_path: Path) -> None:
    """``lerobot-train --policy.type=guardian`` then ``lerobot-eval --env.type=canyon``, the
    README's two commands, run from a scratch folder (their ``outputs/`` land there) with a
    tiny network, three steps and two 300 m flights."""
    train, evaluate = shell_commands("With LeRobot")
    assert Path(train[0]).name == "lerobot-train" and Path(evaluate[0]).name == "lerobot-eval"
    if shutil.which("lerobot-train", path=str(BIN)) is None:
        pytest.skip("lerobot's console scripts are not installed beside this Python")
    env = plugin_environment(tmp_path / "site")

    def run(argv: list[str]) -> None:
        # the README's relative paths: the venv's scripts and the repository's datasets
        argv = [str(BIN / Path(argv[0]).name)] + [
            a.replace("=datasets/", f"={REPO / 'datasets'}/") for a in argv[1:]]
        done = subprocess.run(argv, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, f"{argv[0]} exited {done.returncode}:\n{done.stderr[-4000:]}"

    run(shrink(train, {"--steps": "3", "--save_freq": "3", "--batch_size": "2", "--log_freq": "1",
                       "--num_workers": "0", "--policy.hidden_size": "8", "--policy.seq_len": "8",
                       "--policy.burn_in": "2"}))
    output_dir = next(a.split("=", 1)[1] for a in train if a.startswith("--output_dir="))
    model = tmp_path / output_dir / "checkpoints" / "last" / "pretrained_model"
    for name in ("config.json", "model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json"):
        assert (model / name).is_file(), name
    config = json.loads((model / "config.json").read_text())
    assert config["type"] == "guardian" and list(config["input_features"]) == ["observation.images.raycast"]

    run(shrink(evaluate, {"--env.flight_distance": "300"}))
    eval_dir = next(a.split("=", 1)[1] for a in evaluate if a.startswith("--output_dir="))
    overall = json.loads((tmp_path / eval_dir / "eval_info.json").read_text())["overall"]
    assert overall["n_episodes"] == 2 and 0.0 <= overall["pc_success"] <= 100.0
    assert np.isfinite(overall["avg_sum_reward"])
    videos = [tmp_path / p for p in overall["video_paths"]]  # relative to the command's folder
    assert len(videos) == 2 and all(v.stat().st_size > 0 for v in videos)


@pytest.mark.slow
def test_readme_finetune_commands_run_resume_evaluate_and_bench(tmp_path: Path) -> None:
    """The README's fine-tuning block: a run, its resume, its held-out evaluation and the
    benchmark, from a scratch folder, shrunk to 64-frame iterations of 40-step flights."""
    run, resume, evaluate, bench = shell_commands("Fine-tuning in closed loop (`guardian-policy finetune`)")
    assert run[:2] == ["guardian-policy", "finetune"] and "--resume" in resume
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    short = "{mode: regular, aircraft: f16, control_rate: 20.0, max_steps: 40}"
    small = {"--collect.frames_per_batch": "64", "--collect.parallel": "false", "--eval.episodes": "1",
             "--eval.every": "1", "--collect.env_kwargs": short, "--eval.env_kwargs": short,
             "--ppo.critic_warmup": "0", "--progress": "false"}

    def call(argv: list[str]) -> None:
        exe = [sys.executable, "-m", "guardian_policy.cli"] if argv[0] == "guardian-policy" else [sys.executable]
        argv = exe + [str(REPO / a) if a.startswith("recipes/") else a for a in argv[1:]]
        done = subprocess.run(argv, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, f"{argv} exited {done.returncode}:\n{done.stderr[-4000:]}"

    call(shrink(run, {"--iterations": "1", **small}))
    call(shrink(resume, {"--iterations": "2", **small}))
    out = next(a.split("=", 1)[1] for a in run if a.startswith("--output_dir="))
    steps = [json.loads(ln)["step"] for ln in (tmp_path / out / "metrics.jsonl").read_text().splitlines()
             if json.loads(ln)["kind"] == "train"]
    assert steps == [1, 2]
    call(evaluate + ["--episodes", "1", "--env-kwargs", '{"max_steps": 40}', "--json", "held_out.json"])
    assert json.loads((tmp_path / "held_out.json").read_text())["episodes"] == 1
    call(bench + ["--batches", "1", "--frames", "64", "--serial"])

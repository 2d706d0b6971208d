"""EnvSpec: one record per env, registered from the env's own code.

A user's env (a corridor the tests write into a module of their own, outside the package)
registers its gymnasium id and its record at import; the package then builds its expert,
records it with the expert's action names and task, and flies the experiment on it, all
from the recipe's ``module:id`` alone and with nothing inside the package edited.
"""

from __future__ import annotations

import json
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
import torch

from guardian_policy.envs import (
    CANYON_RUN_ID,
    FOREST_TARGET_ID,
    EnvSpec,
    env_spec,
    register_env,
    registered_envs,
)
from guardian_policy.envs.spec import find_env_spec, resolve

USER_MODULE = "corridor_user_env"
USER_ID = "corridor_user/Corridor-v0"

CORRIDOR = '''
"""A user's env: a point kept inside a corridor, seen as a 3 x 12 x 16 image."""
import gymnasium as gym
import numpy as np

from guardian_policy.envs import EnvSpec, register_env

ID = "corridor_user/Corridor-v0"


class Corridor(gym.Env):
    metadata = {"render_fps": 10}
    dt = 0.1
    fov_deg = (90.0, 60.0)

    def __init__(self, steps: int = 12):
        self.steps = steps
        self.observation_space = gym.spaces.Dict({
            "camera": gym.spaces.Box(0.0, 1.0, (3, 12, 16), np.float32),
            "state": gym.spaces.Box(-10.0, 10.0, (2,), np.float32)})
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def _obs(self):
        img = np.zeros((3, 12, 16), np.float32)
        col = int(np.clip((self.y + 1.0) / 2.0 * 15, 0, 15))
        img[0, :, col] = 1.0
        img[1, 6, 8] = 1.0
        return {"camera": img, "state": np.array([self.y, self.drift], np.float32)}

    def _info(self, crash=False):
        x = float(np.clip((self.y + 1.0) / 2.0, 0.0, 1.0))
        return {"crash": crash, "crash_cause": "wall" if crash else "", "y": self.y,
                "gaze_targets": {"path": np.array([x, 0.5])}}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.y, self.drift, self.t = float(self.np_random.uniform(-0.3, 0.3)), 0.0, 0
        return self._obs(), self._info()

    def step(self, action):
        self.drift += float(self.np_random.normal(0.0, 0.05))
        self.y += 0.1 * (float(np.asarray(action).reshape(-1)[0]) + self.drift)
        self.t += 1
        crash = abs(self.y) > 1.0
        return self._obs(), 1.0 - abs(self.y), crash, self.t >= self.steps, self._info(crash)


class CorridorExpert:
    """Steers back to the center line (it reads the privileged info)."""

    def reset(self, seed=None):
        pass

    def act(self, observation, info):
        return np.array([np.clip(-2.0 * info["y"], -1.0, 1.0)], np.float32)


def last_y(info):
    return {"final_offset": abs(float(info.get("y", 0.0)))}


if ID not in gym.registry:
    gym.register(ID, entry_point=Corridor)
register_env(EnvSpec(env_id=ID, name="Corridor", image_key="camera", action_names=("steer",),
                     expert=CorridorExpert, gaze_targets=("path",), default_control_rate=10.0,
                     record_fields=last_y, task="Keep the point inside the corridor.",
                     reserved_seeds=((100, 199, "expert demonstration"),)))
'''


@pytest.fixture(scope="module")
def user_module(tmp_path_factory) -> str:
    """The user's module on ``sys.path`` (written by the user, not the package)."""
    folder = tmp_path_factory.mktemp("user_code")
    (folder / f"{USER_MODULE}.py").write_text(textwrap.dedent(CORRIDOR))
    sys.path.insert(0, str(folder))
    yield f"{USER_MODULE}:{USER_ID}"
    sys.path.remove(str(folder))


# ---------------------------------------------------------------- the record itself


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"env_id": ""}, "EnvSpec.env_id must be a non-empty string"),
    ({"env_id": "mod:Env-v0"}, "without a module prefix"),
    ({"image_key": 3}, "EnvSpec.image_key"),
    ({"action_names": ["roll"]}, "EnvSpec.action_names must be a tuple"),
    ({"action_names": ()}, "at least one action entry"),
    ({"expert": "no_colon"}, "EnvSpec.expert must be a callable, a 'module:attr'"),
    ({"default_control_rate": 0.0}, "EnvSpec.default_control_rate"),
    ({"ttc": "lidar"}, "EnvSpec.ttc must be one of"),
    ({"video_image": "depth"}, "EnvSpec.video_image"),
    ({"video_scale": 0}, "EnvSpec.video_scale"),
    ({"reserved_seeds": ((5, 2, "x"),)}, "EnvSpec.reserved_seeds"),
])
def test_a_bad_field_is_named(kwargs, match):
    base = {"env_id": "a/B-v0", "name": "B", "image_key": "image", "action_names": ("u",)}
    with pytest.raises(ValueError, match=match):
        EnvSpec(**{**base, **kwargs})


def test_registering_twice_is_a_no_op_and_another_record_needs_replace():
    spec = EnvSpec(env_id="spec_test/A-v0", name="A", image_key="image", action_names=("u",))
    assert register_env(spec) is spec and register_env(spec) is spec
    other = EnvSpec(env_id="spec_test/A-v0", name="A2", image_key="image", action_names=("u",))
    with pytest.raises(ValueError, match="already has an EnvSpec"):
        register_env(other)
    assert register_env(other, replace=True) is env_spec("spec_test/A-v0") is other
    with pytest.raises(TypeError, match="spec must be an EnvSpec"):
        register_env({"env_id": "x"})


def test_the_packages_envs_register_the_same_way():
    assert {CANYON_RUN_ID, FOREST_TARGET_ID} <= set(registered_envs())
    canyon, forest = env_spec(CANYON_RUN_ID), env_spec(FOREST_TARGET_ID)
    assert (canyon.image_key, forest.image_key) == ("raycast", "image")
    assert resolve(canyon.expert).__name__ == "CanyonExpert" and resolve(forest.expert).__name__ == "ForestExpert"
    # the QP models the records name load at the env's control period
    assert resolve(canyon.qp_model)(1.0 / canyon.default_control_rate).B.shape[1] == len(canyon.action_names)
    assert resolve(forest.qp_model)(1.0 / forest.default_control_rate).B.shape[1] == len(forest.action_names)
    assert forest.options_for(5) == {"start": 1, "season": "spring"} and canyon.options_for(5) is None


def test_an_unknown_id_says_how_to_register_one():
    with pytest.raises(ValueError, match=r"has no EnvSpec: registered are .*register_env\(EnvSpec"):
        env_spec("nobody/Nothing-v0")
    assert find_env_spec("nobody/Nothing-v0") is None


def test_a_module_id_imports_only_a_trusted_module(monkeypatch, user_module):
    monkeypatch.delenv("GUARDIAN_POLICY_ENV_MODULES", raising=False)
    if find_env_spec(USER_ID) is None:
        with pytest.raises(ValueError, match=f"names the module '{USER_MODULE}'"):
            env_spec(user_module)
        assert USER_MODULE not in sys.modules
    monkeypatch.setenv("GUARDIAN_POLICY_ENV_MODULES", USER_MODULE)
    assert env_spec(user_module).name == "Corridor" and env_spec(USER_ID) is env_spec(user_module)


# ---------------------------------------------------------------- a user's env, end to end


def test_the_expert_of_a_users_env_is_its_records(monkeypatch, user_module):
    from guardian_policy.pilots import make_expert, make_pilot

    monkeypatch.setenv("GUARDIAN_POLICY_ENV_MODULES", USER_MODULE)
    env_spec(user_module)
    env = gym.make(USER_ID, disable_env_checker=True)
    expert = make_expert(env)
    assert type(expert).__name__ == "CorridorExpert"
    obs, info = env.reset(seed=0)
    info["y"] = 0.25
    assert expert.act(obs, info)[0] == pytest.approx(-0.5)
    # a simulated human flies around it, looking at the env's own gaze targets
    pilot = make_pilot("novice", env)
    pilot.reset(0)
    action = pilot.act(obs, info)
    assert action.shape == (1,) and np.isfinite(action).all()


def test_a_users_env_records_with_its_records_action_names_and_task(monkeypatch, tmp_path, user_module):
    from guardian_policy.recording.config import DatasetConfig, EnvConfig, PilotConfig, RecordConfig
    from guardian_policy.recording.recorder import record_to

    monkeypatch.setenv("GUARDIAN_POLICY_ENV_MODULES", USER_MODULE)
    # no image key, action names or task given: the record supplies them
    cfg = RecordConfig(env=EnvConfig(id=user_module), pilot=PilotConfig(name="expert"),
                       dataset=DatasetConfig(root=str(tmp_path / "ds"), repo_id="local/corridor"),
                       episodes=2, seed=100, progress=False)
    summary = record_to(cfg, tmp_path / "ds", [100, 101])
    assert summary.episodes == 2
    info = json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())
    assert info["features"]["action"]["names"] == ["steer"]
    assert info["features"]["observation.images.camera"]["shape"][-2:] in ([12, 16], [16, 3])
    tasks = (tmp_path / "ds" / "meta" / "tasks.parquet")
    assert tasks.is_file() and b"Keep the point inside the corridor." in tasks.read_bytes()


def test_the_gym_wrapper_finds_a_users_image_through_its_record(monkeypatch, user_module):
    from guardian_policy.coop import SharedAutonomyWrapper
    from guardian_policy.pilots import make_pilot
    from guardian_policy.policies import GuardianConfig, GuardianPolicy

    monkeypatch.setenv("GUARDIAN_POLICY_ENV_MODULES", USER_MODULE)
    env_spec(user_module)
    env = gym.make(USER_ID, disable_env_checker=True)
    torch.manual_seed(0)
    guardian = GuardianPolicy(GuardianConfig(image_shape=(3, 12, 16), action_dim=1, action_low=[-1.0],
                                             action_high=[1.0], hidden_size=8)).eval()
    flight = SharedAutonomyWrapper(env, guardian, make_pilot("expert", env))
    assert flight.observation_key == "camera"
    flight.reset(seed=0)
    *_, info = flight.step()
    assert 0.0 <= info["shared_autonomy"]["intervention"] <= 1.0
    with pytest.raises(ValueError, match="image_key must be an entry"):
        SharedAutonomyWrapper(env, guardian, observation_key="pixels")


def test_a_users_env_flies_the_experiment(monkeypatch, tmp_path, capsys, user_module):
    from guardian_policy.experiment.run import main as experiment_main
    from guardian_policy.policies import GuardianConfig, GuardianPolicy

    monkeypatch.setenv("GUARDIAN_POLICY_ENV_MODULES", USER_MODULE)
    torch.manual_seed(0)
    guardian = tmp_path / "guardian"
    GuardianPolicy(GuardianConfig(image_shape=(3, 12, 16), action_dim=1, action_low=[-1.0], action_high=[1.0],
                                  hidden_size=8, observation_key="observation", fps=10.0)).save_pretrained(guardian)
    recipe = tmp_path / "experiment_corridor.yaml"
    recipe.write_text(textwrap.dedent(f"""\
        env_id: "{user_module}"
        env_kwargs: {{steps: 12}}
        guardian: {guardian}
        guardian_lstm: null
        pilot_model: null
        profiles: [novice]
        conditions: [pilot_alone, guardian_alone, attention_gated_gaze, random_gating]
        first_seed: 0
        rounds: 3
        paper_rounds: 3
        gating: {{d_f: 0.2, random_mean_duration_s: 0.5}}
        tuning: {{first_seed: 500, rounds: 1}}
        sweep: {{d_f: []}}
        video: {{enabled: false}}
        """))
    out = tmp_path / "run"
    assert experiment_main([str(recipe), f"--out={out}", "--workers=1", "--progress=false", "--plots=false"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["config"]["env_id"] == user_module and results["paper"] == {}
    records = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert {r["condition"] for r in records} == {"pilot_alone", "guardian_alone", "attention_gated_gaze",
                                                "random_gating"}
    assert all("final_offset" in r and r["steps"] <= 12 for r in records)  # the record's own fields
    gated = results["conditions"]["attention_gated_gaze"]
    assert 0.0 <= gated["intervention_rate"] <= 1.0
    md = (out / "results.md").read_text()
    # an env that names no paper table gets none of the paper's rows and no canyon legend
    assert "paper: human" not in md and "waypoint" not in md and "No paper table" in md
    # the record's reserved seeds are refused, the message naming them
    assert experiment_main([str(recipe), "--first_seed=150", f"--out={tmp_path / 'refused'}"]) == 2
    assert "overlap Corridor's expert demonstration seeds 100..199" in capsys.readouterr().err


def test_a_users_validation_seeds_are_valid_training_eval_seeds(monkeypatch, user_module):
    """The trainer's closed-loop validation accepts seeds inside the env's own ``validation``
    row, and still refuses the held-out seeds."""
    from guardian_policy.training.config import EvalConfig

    monkeypatch.setenv("GUARDIAN_POLICY_ENV_MODULES", USER_MODULE)
    original = env_spec(user_module)
    register_env(EnvSpec(env_id=USER_ID, name="Corridor", image_key="camera", action_names=("steer",),
                         reserved_seeds=((100, 199, "expert demonstration"), (30_000, 30_049, "validation"))),
                 replace=True)
    try:
        assert EvalConfig(env_id=user_module, first_seed=30_000, episodes=50).first_seed == 30_000
        with pytest.raises(ValueError, match="inside the env's validation seeds 30000..30049"):
            EvalConfig(env_id=user_module, first_seed=30_000, episodes=51)
        with pytest.raises(ValueError, match="test seeds are 0..99"):
            EvalConfig(env_id=user_module, first_seed=0, episodes=4)
    finally:
        register_env(original, replace=True)

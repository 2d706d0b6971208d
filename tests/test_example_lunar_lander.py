"""examples/lunar_lander: the shared-autonomy literature's Lunar Lander, through the public API.

The example lives outside the package: an env (gymnasium's continuous lander with the pad on
a random chunk, seen as a small image), its pad-aware expert, and a script that flies the
package's pilots alone. These tests check the env against gymnasium's checker and its own
contract (pad placement, the image, the outcomes), the expert, the classic pilots'
statistics, the EnvSpec registration, and that the example imports only public names.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from public_api import private_imports

from guardian_policy.pilots import PEER_PILOTS

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "lunar_lander"

# Box2D is the optional extra "lunar" (the Makefile installs it)
pytest.importorskip("Box2D", reason="examples/lunar_lander needs Box2D: pip install -e '.[lunar]'")
if str(EXAMPLE) not in sys.path:
    sys.path.insert(0, str(EXAMPLE))

import fly_pilots as lander_pilots  # noqa: E402
import lunar_lander_pad as lander  # noqa: E402
from lander_expert import PadExpert  # noqa: E402
from lander_raster import PAD  # noqa: E402


def _fly(env: gym.Env, pilot, seed: int) -> dict:
    obs, info = env.reset(seed=seed)
    pilot.reset(seed)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(pilot.act(obs, info))
        done = terminated or truncated
    return info


# ---------------------------------------------------------------- the env


def test_the_env_passes_gymnasiums_checker():
    env = lander.LunarLanderPadEnv()
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert obs["image"].shape == (3, 64, 96) and obs["image"].dtype == np.float32
    assert 0.0 <= obs["image"].min() and obs["image"].max() <= 1.0
    assert obs["state"].shape == (8,)
    assert env.dt == pytest.approx(1 / 50) and len(env.fov_deg) == 2


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="max_steps must be a positive integer"):
        lander.LunarLanderPadEnv(max_steps=0)
    with pytest.raises(ValueError, match="render_mode must be None or 'rgb_array'"):
        lander.LunarLanderPadEnv(render_mode="human")
    env = lander.LunarLanderPadEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(2,\)"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="takes no reset options"):
        env.reset(seed=0, options={"pad": 3})


def test_the_pad_lands_on_every_chunk_and_the_image_draws_it_where_the_waypoint_is():
    env = lander.LunarLanderPadEnv()
    seen: dict[int, int] = {}
    for seed in range(200):
        obs, info = env.reset(seed=seed)
        chunk = info["pad_chunk"]
        seen.setdefault(chunk, seed)
        # the pad is flat over its chunk's three terrain points, centred on its middle one
        assert np.all(info["terrain"][chunk - 1:chunk + 2, 1] == info["pad_y"])
        assert info["pad_x"] == pytest.approx(info["terrain"][chunk, 0])
        u, v = info["gaze_targets"]["waypoint"]
        col, row = min(int(u * 96), 95), min(int(v * 64), 63)
        assert np.allclose(obs["image"][:, row, col], PAD), (seed, col, row)
        if len(seen) == 9 and seed >= 20:
            break
    assert sorted(seen) == list(range(1, 10))
    # the same seed builds the same world
    a, _ = env.reset(seed=seen[5])
    b, _ = env.reset(seed=seen[5])
    assert np.array_equal(a["image"], b["image"])


def test_the_lander_and_its_ground_point_are_gaze_targets_in_view():
    env = lander.LunarLanderPadEnv()
    obs, info = env.reset(seed=1)
    targets = info["gaze_targets"]
    assert set(targets) == {"waypoint", "path", "threat"}
    u, v = targets["path"]
    col, row = int(u * 96), int(v * 64)
    assert not np.allclose(obs["image"][:, row, col], obs["image"][:, 1, 1])  # the lander, not sky
    assert targets["threat"][0] == pytest.approx(u) and targets["threat"][1] > v  # the ground, below


@pytest.mark.parametrize("case", ["expert", "time_out", "spin"])
def test_exactly_one_outcome_at_the_end(case):
    env = lander.LunarLanderPadEnv(max_steps=40 if case == "time_out" else 1000)
    obs, info = env.reset(seed=7)
    expert = PadExpert()
    done, steps = False, 0
    while not done:
        assert not (info["success"] or info["crash"] or info["floating"])
        action = {"expert": expert.act(obs, info), "time_out": np.array([0.3, 0.0]),
                  "spin": np.array([1.0, 1.0])}[case]
        obs, reward, terminated, truncated, info = env.step(action)
        done, steps = terminated or truncated, steps + 1
    outcomes = [k for k in lander.OUTCOMES if info[k]]
    assert len(outcomes) == 1
    assert outcomes[0] == {"expert": "success", "time_out": "floating", "spin": "crash"}[case]
    assert terminated != truncated and truncated == info["floating"]
    assert isinstance(info["crash"], bool) and (info["crash_cause"] != "") == info["crash"]


def test_the_expert_lands_on_a_few_seeds():
    env = gym.make(lander.ENV_ID)
    expert = PadExpert()
    for seed in (0, 1, 2):
        info = _fly(env, expert, seed)
        assert info["success"], (seed, info["crash_cause"], info["steps"])
        assert info["pad_ends"][0] <= info["position"][0] <= info["pad_ends"][1]


def test_the_expert_names_a_bad_gain():
    with pytest.raises(ValueError, match="k_h must be a finite non-negative number"):
        PadExpert(k_h=-1.0)


# ---------------------------------------------------------------- the package's pilots


def _step_statistics(name: str, **kwargs) -> tuple[int, int]:
    """Fly the package's ``name`` pilot around the expert; count (events, trials): noisy,
    steps whose action is not the expert's; laggy, steps repeating the previous action
    among those where the expert's fresh action differs from it."""
    from guardian_policy.pilots import make_pilot

    env = gym.make(lander.ENV_ID)
    pilot, reference = make_pilot(name, env, **kwargs), PadExpert()  # the expert is stateless
    events = trials = seed = 0
    while trials < 2000:
        obs, info = env.reset(seed=seed)
        pilot.reset(seed)
        seed, done, last = seed + 1, False, None
        while not done:
            fresh = reference.act(obs, info)
            action = pilot.act(obs, info)
            if name in ("noisy", "peer_noisy"):
                trials, events = trials + 1, events + (not np.array_equal(action, fresh))
            elif last is not None and not np.array_equal(fresh, last):
                trials, events = trials + 1, events + np.array_equal(action, last)
            last = action
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
    return events, trials


@pytest.mark.parametrize(("name", "kwargs", "p"), [("noisy", {"eps": 0.3}, 0.3),
                                                    ("laggy", {"p_repeat": 0.85}, 0.85),
                                                    ("peer_noisy", {}, 0.3), ("peer_laggy", {}, 0.85)])
def test_the_classic_pilots_per_step_statistics(name, kwargs, p):
    """The package's pilots with the peers' parameters, and its names for them
    (``PEER_PILOTS``, the experiment's profiles), corrupt the expert at the peers' rates."""
    events, n = _step_statistics(name, **kwargs)
    # binomial: within 4 standard deviations (a false alarm about once in 16,000 runs)
    assert abs(events - n * p) <= 4 * math.sqrt(n * p * (1 - p)), (events, n, p)


def test_the_envspec_is_registered_and_builds_the_pilots(monkeypatch):
    from guardian_policy.envs import env_spec
    from guardian_policy.pilots import make_expert, make_pilot

    spec = env_spec(lander.ENV_ID)
    assert (spec.name, spec.image_key, spec.action_names) == ("LunarLanderPad", "image", ("main", "lateral"))
    assert spec.expert is PadExpert and spec.default_control_rate == 50.0
    assert set(spec.gaze_targets) == {"waypoint", "path", "threat"} and spec.task
    _, info = lander.LunarLanderPadEnv().reset(seed=0)
    assert spec.record_fields(info) == {"success": False, "floating": False, "pad_chunk": info["pad_chunk"]}
    monkeypatch.setenv("GUARDIAN_POLICY_ENV_MODULES", "lunar_lander_pad")
    assert env_spec(f"lunar_lander_pad:{lander.ENV_ID}") is spec
    with pytest.raises(ValueError, match="overlap LunarLanderPad's expert demonstration seeds"):
        spec.check_seeds(range(20000, 20010), "evaluation")
    spec.check_seeds(range(0, 300), "evaluation")  # the README's seeds are free
    env = gym.make(lander.ENV_ID)
    assert isinstance(make_expert(env), PadExpert)
    pilot = make_pilot("novice", env)
    obs, info = env.reset(seed=0)
    pilot.reset(0)
    action = pilot.act(obs, info)
    assert action.shape == (2,) and np.isfinite(action).all()
    assert pilot.gaze(0.0).t == 0.0


# ---------------------------------------------------------------- public API only


def test_the_checker_finds_private_imports():
    assert private_imports("from guardian_policy.envs.spec import resolve") == [
        "from guardian_policy.envs.spec import ..."]
    assert private_imports("import guardian_policy.utils.checks") == ["import guardian_policy.utils.checks"]
    assert private_imports("from guardian_policy.pilots import _Wrapped") == [
        "from guardian_policy.pilots import _Wrapped"]
    assert private_imports("from guardian_policy import training") == ["from guardian_policy import training"]
    assert private_imports("import guardian_policy\nguardian_policy.envs._SPECS") == ["guardian_policy..._SPECS"]
    assert private_imports("from guardian_policy.pilots import make_pilot\nimport guardian_policy.coop") == []


def test_the_example_imports_only_the_public_api():
    files = sorted(EXAMPLE.glob("*.py"))
    assert {f.name for f in files} >= {"lunar_lander_pad.py", "lander_expert.py", "fly_pilots.py"}
    found = {f.name: private_imports(f.read_text()) for f in files}
    assert all(not v for v in found.values()), found


# ---------------------------------------------------------------- the guardian

RECIPES = EXAMPLE / "recipes"
SHIPPED_GUARDIAN = EXAMPLE / "guardian_lander_cfc"
SHIPPED_PILOT_MODEL = EXAMPLE / "lander_pilot_intermediate"


def _reserved(use: str) -> range:
    first, last = next((a, b) for a, b, u in lander.SPEC.reserved_seeds if u == use)
    return range(first, last + 1)


def _seeds_in(seeds: range, use: str) -> bool:
    reserved = _reserved(use)
    return seeds.start in reserved and seeds.stop - 1 in reserved


def test_the_guardian_recipes_parse_and_use_the_envspecs_seeds():
    from guardian_policy.recording.record import parse_config as parse_record
    from guardian_policy.training.dagger import parse_config as parse_dagger
    from guardian_policy.training.dagger import plan

    rec = parse_record([str(RECIPES / "record_lander_expert.yaml")])
    assert rec.env.id == f"lunar_lander_pad:{lander.ENV_ID}" and rec.pilot.name == "expert"
    assert rec.env.image_key == lander.SPEC.image_key and rec.env.fps == 50
    assert _seeds_in(range(rec.seed, rec.seed + rec.episodes), "expert demonstration")
    assert rec.dataset.root.startswith("data_local/")

    dagger = parse_dagger([str(RECIPES / "dagger_lander.yaml")])
    train = dagger.train
    assert train.data.root == rec.dataset.root and train.data.image_name == rec.env.image_key
    assert tuple(train.policy.image_shape) == lander.IMAGE_SHAPE and train.policy.action_dim == 2
    # each round's checkpoint is picked by flying the EnvSpec's validation seeds
    assert train.eval.metric == "success_rate" and train.eval.episodes > 0
    assert _seeds_in(range(train.eval.first_seed, train.eval.first_seed + train.eval.episodes), "validation")
    rounds = plan(dagger)
    assert len(rounds) == dagger.rounds + 1
    for r in rounds[1:]:
        seeds = range(r.record.seed, r.record.seed + r.record.episodes)
        assert _seeds_in(seeds, "DAgger"), (r.round, seeds)
        # the learner flies whole episodes and the expert labels every frame
        assert r.record.augment.mode == "policy" and r.record.augment.start_probability == 1.0
        assert r.record.augment.min_steps >= lander.MAX_STEPS and r.record.pilot.name == "expert"


def test_the_pilot_model_and_experiment_recipes_use_the_envspecs_seeds():
    from guardian_policy.experiment.config import ExperimentConfig
    from guardian_policy.recording.record import parse_config as parse_record
    from guardian_policy.training.config import parse_config as parse_train
    from guardian_policy.utils.recipes import parse_recipe

    rec = parse_record([str(RECIPES / "record_lander_pilot.yaml")])
    assert rec.pilot.name == "profile" and rec.pilot.profile in lander_pilots.profile_names()
    assert _seeds_in(range(rec.seed, rec.seed + rec.episodes), "pilot demonstration")
    assert not rec.augment.enabled  # f_R imitates the pilot as it flies
    f_r = parse_train([str(RECIPES / "pilot_imitation_lander.yaml")])
    assert f_r.data.root == rec.dataset.root and tuple(f_r.policy.image_shape) == lander.IMAGE_SHAPE

    exp = parse_recipe(ExperimentConfig, [str(RECIPES / "experiment_lunar.yaml")])
    assert exp.env_id == f"lunar_lander_pad:{lander.ENV_ID}"
    assert set(PEER_PILOTS) <= set(exp.profiles)
    # the peers' protocol: 3 x 100 episodes on seeds no recording, validation or tuning uses
    assert exp.seeds == list(range(300))
    assert exp.guardian == str(SHIPPED_GUARDIAN.relative_to(EXAMPLE.parents[1]))
    assert exp.pilot_model == str(SHIPPED_PILOT_MODEL.relative_to(EXAMPLE.parents[1]))
    # the recipe holds the values its tuning table chose (results.md prints the table as
    # their source), each a value its grid flew, inside the grid
    table = json.loads((EXAMPLE.parents[1] / exp.tuning_table).read_text())
    chosen, g = table["chosen"], exp.gating
    assert (g.d_f, g.d_f_saliency, g.blend_alpha) == (chosen["d_f"], chosen["d_f_saliency"], chosen["blend_alpha"])
    assert g.random_mean_duration_s == pytest.approx(chosen["random_mean_duration_s"], abs=5e-5)
    assert g.random_rate == pytest.approx(chosen["random_rate"], abs=5e-5)
    for grid in table["grids"].values():
        values = [row["value"] for row in grid["rows"]]
        assert values == getattr(exp.tuning, grid["parameter"]), grid["parameter"]
        assert grid["chosen"] in values[1:-1], grid
    assert table["seeds"] == list(range(exp.tuning.first_seed, exp.tuning.first_seed + exp.tuning.rounds))


def test_the_shipped_guardian_lands_the_first_held_out_seeds():
    """Closed loop, compared statistically (a flight is chaotic across CPUs): the shipped
    guardian landed 99 % of seeds 0..299 alone (README); at that rate 8 or more of 10 land
    with probability 1 - 1e-4."""
    import torch

    from guardian_policy.pilots import NetworkPilot
    from guardian_policy.policies import GuardianPolicy

    torch.set_num_threads(1)
    policy = GuardianPolicy.from_pretrained(str(SHIPPED_GUARDIAN), write_saliency=False).eval()
    assert tuple(policy.config.image_shape) == lander.IMAGE_SHAPE
    assert (SHIPPED_GUARDIAN / "model.safetensors").stat().st_size < 2_000_000
    pilot = NetworkPilot(policy, dt=1.0 / policy.config.fps)
    env = gym.make(lander.ENV_ID)
    with torch.no_grad():
        outcomes = [_fly(env, pilot, seed) for seed in range(10)]
    env.close()
    assert sum(info["success"] for info in outcomes) >= 8, [next(k for k in lander.OUTCOMES if i[k]) for i in outcomes]


def test_the_experiment_flies_the_shipped_guardian_and_pilot_model_from_outside_the_package(tmp_path, monkeypatch):
    """``guardian-policy experiment`` on the example's recipe at test size: the peers' laggy
    pilot, f_R's saliency gating and the blend, every record carrying the env's own fields."""
    from guardian_policy.experiment.run import main as experiment_main

    monkeypatch.setenv("GUARDIAN_POLICY_ENV_MODULES", "lunar_lander_pad")
    monkeypatch.chdir(EXAMPLE.parents[1])  # the recipe's policy folders are relative to the repository
    out = tmp_path / "run"
    assert experiment_main([str(RECIPES / "experiment_lunar.yaml"), f"--out={out}", "--rounds=2",
                            "--paper_rounds=2", "--profiles=[peer_laggy]", "--sweep.d_f=[]",
                            "--conditions=[pilot_alone,attention_gated_saliency,linear_blend]",
                            "--workers=1", "--progress=false", "--plots=false"]) == 0
    records = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert sorted((r["condition"], r["seed"]) for r in records) == sorted(
        (c, s) for c in ("pilot_alone", "attention_gated_saliency", "linear_blend") for s in (0, 1))
    assert all({"success", "floating", "pad_chunk"} <= set(r) and r["profile"] == "peer_laggy" for r in records)
    results = json.loads((out / "results.json").read_text())
    assert results["paper"] == {} and 0.0 <= results["conditions"]["linear_blend"]["success_rate"] <= 1.0
    assert results["conditions"]["pilot_alone"]["intervention_rate"] == 0.0



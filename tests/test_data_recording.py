"""Recording: round trip within the stated quantization, regeneration from metadata,
augmentation labels, the recipe CLI and its errors."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from guardian_policy.data import IMAGE_QUANTIZATION, make_features
from guardian_policy.data.loading import open_dataset
from guardian_policy.data.metadata import read_episode_meta
from guardian_policy.recording.recorder import record_to
from guardian_policy.recording.toy import TOY_ID, toy_record_config

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("rec") / "toy"
    cfg = toy_record_config(str(root), episodes=3, max_steps=25, seed=7)
    cfg.augment.enabled = True
    cfg.augment.warmup_steps = 2
    cfg.augment.start_probability = 0.3
    summary = record_to(cfg, root, [7, 8, 9])
    return root, summary


def _columns(root):
    ds = open_dataset(root)
    return ds, ds.hf_dataset.with_format("numpy")[:]


def test_round_trip_equals_regenerated_flight(recorded):
    """Re-flying each episode from its stored seed and applied actions reproduces the
    recorded frames: the float copy bit-exact, the 8-bit image within 0.5/255."""
    root, summary = recorded
    ds, cols = _columns(root)
    assert ds.meta.total_episodes == summary.episodes == 3
    assert ds.meta.total_frames == summary.frames == int(len(cols["index"]))
    meta = read_episode_meta(root)
    assert [m["seed"] for m in meta] == [7, 8, 9]
    for m in meta:
        rows = np.flatnonzero(cols["episode_index"] == m["episode_index"])
        assert len(rows) == m["length"]
        env = gym.make(m["env"]["id"], **m["env"]["kwargs"])
        obs, _ = env.reset(seed=m["seed"])
        for k, r in enumerate(rows):
            img = obs["camera"]
            np.testing.assert_array_equal(cols["complementary_info.camera_float"][r], img)
            back = cols["observation.images.camera"][r].transpose(2, 0, 1) / 255.0
            assert np.abs(back - img).max() <= IMAGE_QUANTIZATION + 1e-7
            np.testing.assert_array_equal(cols["observation.state"][r], obs["state"])
            assert cols["frame_index"][r] == k
            obs, reward, term, trunc, info = env.step(cols["complementary_info.applied_action"][r])
            assert cols["next.reward"][r] == np.float32(reward)
            assert bool(cols["crash"][r]) == info["crash"]
            assert bool(cols["next.done"][r]) == (term or trunc or k == len(rows) - 1)
        assert term or trunc
        env.close()


def test_replay_tool_regenerates_episodes(recorded):
    from guardian_policy.recording.replay import replay_episode

    root, _ = recorded
    for ep in range(3):
        r = replay_episode(root, ep)
        assert r["max_image_error"] == 0.0 and r["max_state_error"] == 0.0 and r["same_end"]
    with pytest.raises(ValueError, match="episode must be an episode of"):
        replay_episode(root, 7)


def test_lerobot_reader_agrees_with_columns(recorded):
    """LeRobot's own __getitem__ returns the image as float (C, H, W) in [0, 1]."""
    root, _ = recorded
    ds, cols = _columns(root)
    item = ds[5]
    assert tuple(item["observation.images.camera"].shape) == (3, 12, 16)
    np.testing.assert_allclose(item["complementary_info.camera_float"].numpy(), cols["complementary_info.camera_float"][5])
    assert (
        np.abs(item["observation.images.camera"].numpy() - cols["complementary_info.camera_float"][5]).max()
        <= IMAGE_QUANTIZATION + 1e-7
    )


def test_augmentation_relabels_with_pilot_action(recorded):
    """Perturbed frames apply a held random action but keep the pilot's action as label;
    unperturbed frames apply the label."""
    root, _ = recorded
    _, cols = _columns(root)
    pert = cols["perturbed"].astype(bool)
    assert pert.any() and (~pert).any()
    np.testing.assert_array_equal(cols["action"][~pert], cols["complementary_info.applied_action"][~pert])
    assert (np.abs(cols["action"][pert] - cols["complementary_info.applied_action"][pert]).max(axis=1) > 0).all()
    gaze = cols["observation.gaze"]
    assert (gaze[:, 2] == 1).all() and (gaze[:, :2] >= 0).all() and (gaze[:, :2] <= 1).all()


def test_features_and_per_episode_metadata(recorded):
    root, _ = recorded
    info = json.loads((root / "meta" / "info.json").read_text())
    f = info["features"]
    assert f["observation.images.camera"]["dtype"] == "image"
    assert f["complementary_info.camera_float"]["dtype"] == "float32"
    assert f["observation.state"]["names"] == ["y", "z", "vy", "vz"]
    for key in (
        "action",
        "complementary_info.applied_action",
        "observation.gaze",
        "crash",
        "waypoint_caught",
        "intervention",
        "perturbed",
        "next.reward",
        "next.done",
    ):
        assert key in f
    assert info["fps"] == 20 and info["codebase_version"] == "v3.0"
    assert not (root / "images").exists()
    m = read_episode_meta(root)[0]
    assert {"seed", "pilot", "env", "augment", "length", "crash", "crash_cause"} <= set(m)


def test_make_features_rejects_bad_spaces():
    env = gym.make(TOY_ID)
    with pytest.raises(ValueError, match="image_key must name an entry"):
        make_features(env.observation_space, env.action_space, image_key="rgb")
    with pytest.raises(TypeError, match="observation_space must be a gymnasium Dict"):
        make_features(env.observation_space["camera"], env.action_space, image_key="camera")
    with pytest.raises(ValueError, match="state_names must have 4 entries"):
        make_features(
            env.observation_space, env.action_space, image_key="camera", state_names=["a"]
        )


def _toy_recipe(tmp_path, root, episodes: int, progress: bool = False):
    """A recording recipe of the toy env's pilot (5-step episodes) into ``root``."""
    recipe = tmp_path / "toy.yaml"
    recipe.write_text(
        f"env:\n  id: '{TOY_ID}'\n  image_key: camera\n  kwargs: {{max_steps: 5}}\n"
        f"pilot:\n  name: toy\ndataset:\n  root: {root}\nepisodes: {episodes}\n"
        f"progress: {str(progress).lower()}\n"
    )
    return recipe


def test_cli_recipe_and_overrides(tmp_path):
    from guardian_policy.recording.record import main, parse_config

    root = tmp_path / "cli"
    recipe = _toy_recipe(tmp_path, root, episodes=4)
    # draccus merges a dict override into the recipe's dict
    cfg = parse_config([str(recipe), "--episodes=2", "--env.kwargs={max_steps: 6}"])
    assert cfg.episodes == 2 and cfg.env.kwargs == {"max_steps": 6}
    assert main([str(recipe), "--episodes=2", "--env.kwargs={max_steps: 6}"]) == 0
    assert json.loads((root / "meta" / "info.json").read_text())["total_frames"] == 12


def test_a_resumed_recordings_progress_counts_the_episodes_already_there(tmp_path, capsys):
    from guardian_policy.recording.record import main

    root = tmp_path / "resumed"
    recipe = _toy_recipe(tmp_path, root, episodes=2, progress=True)
    assert main([str(recipe)]) == 0
    capsys.readouterr()
    assert main([str(recipe), "--episodes=5"]) == 0
    err = capsys.readouterr().err
    # the bar counts from the 2 episodes already there: it ends at 5/5 and never shows 1/5
    # (counted from 0 it would end at 3/5)
    assert "| 5/5 [" in err and "| 1/5 [" not in err, err
    assert "recorded 3 episodes (after the 2 already there)" in err


def test_cli_errors_and_overwrite_after_checks(tmp_path, capsys):
    """Recipe and folder errors print ``error: ...`` and exit 2 (no traceback), through
    the ``guardian-policy`` entry point too; ``overwrite`` removes the old dataset only
    once the config has been checked (a bad pilot leaves it whole, with one worker or two)."""
    from guardian_policy.cli import main as cli_main
    from guardian_policy.recording.record import main

    root = tmp_path / "cli"
    recipe = _toy_recipe(tmp_path, root, episodes=2)
    assert main([str(recipe)]) == 0
    capsys.readouterr()

    def fails(argv, match):
        assert cli_main(["record", *argv]) == 2
        err = capsys.readouterr().err
        assert "\nerror: " in "\n" + err and match in err and "Traceback" not in err, err

    fails([str(recipe)], "already exists and holds all 2 requested episodes")
    fails([str(recipe), "--episodes=1"], "holds episodes of seeds 1, which this recording does not")
    fails([str(recipe), "--max_steps=3"], "holds a recording of another config (max_steps: None there, 3 here)")
    fails([str(tmp_path / "nope.yaml")], "RECIPE must be a YAML file")
    commit = root / "meta" / "guardian_commit.json"
    commit.rename(tmp_path / "commit.json")  # as an older recorder left its datasets
    fails([str(recipe), "--episodes=3"], "without meta/guardian_commit.json (an older version's)")
    (tmp_path / "commit.json").rename(commit)
    fails([str(recipe), "--no_such_field=1"], "no_such_field")
    for workers in ("1", "2"):
        fails([str(recipe), "--dataset.overwrite=true", "--pilot.name=ghost", f"--workers={workers}"],
              "pilot.name must be one of")
        assert open_dataset(root).meta.total_episodes == 2
        assert not (tmp_path / ".cli.parts").exists()
    assert main([str(recipe), "--episodes=1", "--dataset.overwrite=true"]) == 0
    assert "dataset.overwrite: removing" in capsys.readouterr().err
    assert open_dataset(root).meta.total_episodes == 1


def test_unknown_pilot_and_missing_profile(tmp_path):
    cfg = toy_record_config(str(tmp_path / "x"), episodes=1)
    cfg.pilot.name = "nobody"
    with pytest.raises(ValueError, match="pilot.name must be one of"):
        record_to(cfg, tmp_path / "x", [0])
    cfg.pilot.name = "profile"
    with pytest.raises(ValueError, match="pilot.profile must name a simulated pilot profile"):
        record_to(cfg, tmp_path / "x", [0])
    cfg.pilot.profile = "nobody_we_know"
    with pytest.raises(ValueError, match="pilot.name must be one of .*'novice'"):
        record_to(cfg, tmp_path / "y", [0])
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_registered_pilot_hook(tmp_path):
    from guardian_policy.pilots import register_pilot, unregister_pilot
    from guardian_policy.recording.toy import ToyPilot

    register_pilot("toy_calm", lambda env, **kw: ToyPilot(noise=0.0))
    try:
        cfg = toy_record_config(str(tmp_path / "h"), episodes=1, max_steps=3)
        cfg.pilot.name = "toy_calm"
        assert record_to(cfg, tmp_path / "h", [0]).frames == 3
        with pytest.raises(ValueError, match="already registered"):
            register_pilot("toy_calm", ToyPilot)
    finally:
        unregister_pilot("toy_calm")


def test_recipes_parse():
    from guardian_policy.recording.record import parse_config

    expert = parse_config([str(REPO / "recipes" / "record_canyon_expert.yaml")])
    assert expert.env.id == "guardian_policy/CanyonRun-v0" and expert.pilot.name == "expert"
    from guardian_policy.envs.canyon.aircraft import AIRCRAFT

    # an F-16 episode flies the default 9 km at the model's cruise speed
    hours = expert.episodes * 9000 / AIRCRAFT["f16"].cruise_speed / 3600
    assert 1.9 < hours < 2.2
    pilot = parse_config([str(REPO / "recipes" / "record_canyon_pilot.yaml")])
    assert pilot.pilot.name == "profile" and pilot.pilot.profile


def test_state_perturbation_uses_env_hook():
    from guardian_policy.recording.augment import AugmentConfig, Perturber

    calls = []

    class Core:
        def perturb(self, rng, position_m, heading_rad, attitude_rad):
            calls.append((position_m, heading_rad, attitude_rad))

    cfg = AugmentConfig(
        enabled=True,
        mode="state",
        start_probability=1.0,
        warmup_steps=1,
        min_steps=3,
        max_steps=3,
        position_m=5.0,
    )
    p = Perturber(cfg, -np.ones(2), np.ones(2), Core())
    p.reset(0)
    label = np.array([0.1, -0.2], np.float32)
    out = [p(t, label) for t in range(5)]
    assert [f for _, f in out] == [False, True, True, True, True]  # a new burst starts at t=4
    assert all(a is label for a, _ in out) and len(calls) == 2 and calls[0][0] == 5.0
    with pytest.raises(ValueError, match="augment.mode='state' needs an env with a perturb"):
        Perturber(cfg, -np.ones(2), np.ones(2), gym.make(TOY_ID))
    with pytest.raises(ValueError, match="augment.min_steps and augment.max_steps"):
        AugmentConfig(min_steps=5, max_steps=2)


def _replay_config(root, source, max_steps=25, **env_kwargs):
    cfg = toy_record_config(str(root), episodes=3, max_steps=max_steps, seed=7, **env_kwargs)
    cfg.pilot.name, cfg.pilot.kwargs = "replay", {"root": str(source)}
    return cfg


def test_replay_pilot_re_records_under_another_sensor(recorded, tmp_path):
    """Re-recording with the replay pilot keeps every label, applied action, perturbation
    flag, gaze and state of the source (its perturbed frames included); with the same env
    kwargs the images are bit-identical too, with a smaller image only the images change."""
    source, _ = recorded
    _, src = _columns(source)
    assert (src["action"] != src["complementary_info.applied_action"]).any()  # the fixture has perturbed frames
    same = record_to(_replay_config(tmp_path / "same", source), tmp_path / "same", [7, 8, 9])
    small = record_to(_replay_config(tmp_path / "small", source, rows=6, cols=8),
                      tmp_path / "small", [7, 8, 9])
    assert same.frames == small.frames == len(src["index"])
    _, a = _columns(tmp_path / "same")
    _, b = _columns(tmp_path / "small")
    for key in ("action", "complementary_info.applied_action", "perturbed", "observation.gaze", "observation.state",
                "next.reward", "crash", "episode_index", "frame_index"):
        np.testing.assert_array_equal(a[key], src[key], err_msg=key)
        np.testing.assert_array_equal(b[key], src[key], err_msg=key)
    np.testing.assert_array_equal(a["complementary_info.camera_float"], src["complementary_info.camera_float"])
    assert b["complementary_info.camera_float"].shape[1:] == (3, 6, 8)
    assert [m["pilot"]["name"] for m in read_episode_meta(tmp_path / "small")] == ["replay"] * 3


def test_replay_pilot_refuses_a_flight_that_departs(recorded, tmp_path):
    source, _ = recorded
    with pytest.raises(ValueError, match="seed must be a seed of an episode"):
        record_to(_replay_config(tmp_path / "a", source), tmp_path / "a", [99])
    # other dynamics (a 10 Hz step): the state departs at the second frame
    with pytest.raises(ValueError, match="state departs from the recording"):
        record_to(_replay_config(tmp_path / "b", source, fps=10), tmp_path / "b", [7])
    # a shorter episode cap: the flight ends before the recording does
    with pytest.raises(ValueError, match="ended after 10"):
        record_to(_replay_config(tmp_path / "c", source, max_steps=10), tmp_path / "c", [7])
    # the source's perturbations are replayed; new ones on top would mislabel the metadata
    augmented = _replay_config(tmp_path / "d", source)
    augmented.augment.enabled = True
    with pytest.raises(ValueError, match="augment.enabled must be false with a dataset replay"):
        record_to(augmented, tmp_path / "d", [7])
    assert not any((tmp_path / d).exists() for d in "abcd")

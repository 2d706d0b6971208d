"""The applications end to end: headless play with scripted keys, and the pilots' flights."""

import numpy as np
import pytest
import torch

from guardian_policy.apps.demo import markdown_table, summarize
from guardian_policy.apps.fly import fly_episode, fly_many
from guardian_policy.apps.play import play
from guardian_policy.pilots import load_profiles
from guardian_policy.policies import GuardianConfig, GuardianPolicy
from guardian_policy.utils.stats import wilson_interval

ENV = "guardian_policy/CanyonRun-v0"
SHORT = {"flight_distance": 600.0}


@pytest.fixture(scope="module")
def guardian_dir(tmp_path_factory):
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("guardian") / "g"
    GuardianPolicy(GuardianConfig(observation_key="raycast")).save_pretrained(path)
    return path


def test_headless_play_with_scripted_keys(guardian_dir):
    script = lambda k: {"right"} if k < 10 else ({"down"} if k < 20 else set())  # noqa: E731
    summary = play("canyon", str(guardian_dir), gaze="none", seed=3, max_steps=30, chase=False,
                   realtime=False, script=script, env_kwargs=SHORT)
    assert summary["steps"] == 30 or summary["crash"]
    # no valid gaze at all: after max_stale_s the guardian holds the stick
    assert summary["intervention_rate"] > 0.5


def test_headless_play_records_a_loadable_dataset(guardian_dir, tmp_path):
    from guardian_policy.data.loading import load_frames

    summary = play("canyon", str(guardian_dir), gaze="none", seed=4, max_steps=12, chase=False,
                   realtime=False, script=lambda k: {"left"}, env_kwargs=SHORT, record=str(tmp_path / "flight"))
    frames = load_frames(tmp_path / "flight")
    actions = frames.columns["action"]
    assert len(actions) == summary["steps"] == 12 and list(frames.episodes) == [0]
    assert np.all(np.abs(actions) <= 1.0)


def test_play_rejects_bad_arguments(guardian_dir):
    with pytest.raises(ValueError, match="env_name must be one of"):
        play("moon", str(guardian_dir))
    with pytest.raises(ValueError, match="gaze must be"):
        play("canyon", str(guardian_dir), gaze="telepathy")


def test_fly_many_is_independent_of_workers():
    one = fly_many(ENV, ["noop", "expert"], [10_001, 10_002], workers=1, env_kwargs=SHORT, progress=False)
    two = fly_many(ENV, ["noop", "expert"], [10_001, 10_002], workers=2, env_kwargs=SHORT, progress=False)
    assert [r.__dict__ for r in one] == [r.__dict__ for r in two]
    table = summarize(one)
    assert set(table) == {"noop", "expert"}
    assert "| noop |" in markdown_table(table)


def test_trace_records_the_flight():
    result, trace = fly_episode(ENV, "novice", 10_004, SHORT, trace=True)
    assert trace["action"].shape == (result.steps, 2)
    assert trace["gaze"].shape == (result.steps, 3)
    assert np.isfinite(trace["position"]).all()


def test_demo_writes_table_and_plots(tmp_path):
    import json

    from guardian_policy.apps.demo import run_demo

    report = run_demo(tmp_path, episodes=1, seed=10_005, workers=2)
    saved = json.loads((tmp_path / "results.json").read_text())
    assert set(saved["table"]) == {"expert", *load_profiles()}
    assert all(row["episodes"] == 1 for row in saved["table"].values())
    for name in report["plots"]:
        assert (tmp_path / name).stat().st_size > 1000
    assert "| expert |" in (tmp_path / "results.md").read_text()


def test_forest_demo_flies_the_forest_pilots(tmp_path):
    import json

    from guardian_policy.apps.demo import run_demo

    # 2 s flights at a tiny resolution: the pilots fly on the state, not the image
    forest = {"resolution": (18, 32), "max_time": 2.0}
    report = run_demo(tmp_path, episodes=1, seed=3, workers=1, env="forest", env_kwargs=forest)
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["env"] == "guardian_policy/ForestTarget-v0"
    assert saved["pilots"] == ["expert", *load_profiles()] and set(saved["table"]) == set(saved["pilots"])
    assert all(ep["steps"] == 20 and ep["success"] is not None for ep in saved["episodes"])
    # ForestTarget reports reaching the chair, not waypoints
    assert all("success_rate" in row and "waypoint_fraction" not in row for row in saved["table"].values())
    md = (tmp_path / "results.md").read_text()
    assert md.startswith("# ForestTarget:") and "target reached" in md and "waypoints" not in md
    for name in report["plots"]:
        assert (tmp_path / name).stat().st_size > 1000


def test_demo_rejects_an_unknown_env(tmp_path, capsys):
    from guardian_policy.apps.demo import run_demo
    from guardian_policy.cli import build_parser

    with pytest.raises(ValueError, match=r"env must be one of \['canyon', 'forest'\]\. Got 'moon'"):
        run_demo(tmp_path, episodes=1, env="moon")
    assert not any(tmp_path.iterdir())  # refused before any output
    assert build_parser().parse_args(["demo", "--env", "forest"]).env == "forest"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["demo", "--env", "moon"])
    assert "invalid choice: 'moon'" in capsys.readouterr().err


@pytest.mark.parametrize("k,n", [(23, 50), (0, 10), (10, 10), (3, 100)])
def test_wilson_interval_matches_scipy(k, n):
    from scipy.stats import binomtest

    ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert wilson_interval(k, n) == pytest.approx((ref.low, ref.high), abs=1e-6)


def test_fly_episode_reports_what_the_env_reports():
    # ForestTarget reports success and no waypoints; a 2 s flight at a tiny resolution
    forest = {"resolution": (18, 32), "max_time": 2.0}
    result, _ = fly_episode("guardian_policy/ForestTarget-v0", "expert", 3, forest)
    assert isinstance(result.success, bool) and result.steps == 20
    assert result.waypoints_caught is result.waypoints_total is result.distance is None
    canyon, _ = fly_episode(ENV, "expert", 10_001, SHORT)
    assert canyon.success is None and canyon.waypoints_total >= 0 and canyon.distance > 0

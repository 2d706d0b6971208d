"""The real-drone protocol in simulation (``recipes/experiment_forest.yaml``): a mini forest
experiment end to end, its figures against a hand computation, the start-point schedule and
the obstacle time-to-collision gate."""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.stats import fisher_exact, mannwhitneyu
from test_experiment_run import assert_close_tree

from guardian_policy.coop.gates import ObstacleTimeToCollisionGate, obstacle_time_to_collision
from guardian_policy.envs.forest.spec import FOREST_SPEC
from guardian_policy.envs.forest.world import SEASONS as FOREST_SEASONS
from guardian_policy.envs.forest.world import evaluation_schedule as forest_reset_options
from guardian_policy.experiment.config import ExperimentConfig
from guardian_policy.experiment.envs import experiment_env
from guardian_policy.experiment.run import main as experiment_main
from guardian_policy.experiment.summary import PAPER_FIELD
from guardian_policy.policies import GuardianConfig, GuardianPolicy
from guardian_policy.utils.recipes import RecipeError, parse_recipe

REPO = Path(__file__).resolve().parents[1]
RECIPE = str(REPO / "recipes" / "experiment_forest.yaml")
MAX_TIME = 1.0  # s: 10 control steps at 10 Hz
CONDITIONS = ("pilot_alone", "guardian_alone", "attention_gated_gaze", "risk_filter")
FIELD_KEYS = {"max_deviation_mean", "max_deviation_std", "max_deviation_ci", "max_speed_mean",
              "max_speed_std", "max_speed_ci", "success_rate", "success_rate_ci", "success_rate_count"}


@pytest.fixture(scope="module")
def guardian(tmp_path_factory) -> str:
    """An untrained drone-preset guardian on the small 72x128 image (fast, deterministic)."""
    root = tmp_path_factory.mktemp("forest_policy") / "cfc"
    torch.manual_seed(0)
    GuardianPolicy(GuardianConfig(preset="drone", image_shape=(3, 72, 128), action_dim=4,
                                  action_low=[-1.0] * 4, action_high=[1.0] * 4,
                                  state_indices=[3, 4, 5, 6, 7, 9], fps=10.0)).save_pretrained(root)
    return str(root)


def mini_args(guardian: str, out: Path) -> list[str]:
    """The shipped recipe cut down: 2 profiles x 2 flights, 4 conditions, 1 s flights, no tuning."""
    return [RECIPE, f"--guardian={guardian}",
            f"--env_kwargs={{resolution: [72, 128], control_rate: 10.0, max_time: {MAX_TIME}}}",
            "--profiles=[novice, proficient]", f"--conditions=[{', '.join(CONDITIONS)}]",
            "--rounds=2", "--paper_rounds=2", "--gating.random_mean_duration_s=0.5",
            "--video.profile=novice", f"--out={out}", "--workers=1", "--progress=false"]


@pytest.fixture(scope="module")
def run(guardian, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("forest_run") / "run"
    assert experiment_main(mini_args(guardian, out)) == 0
    return out


def _records(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]


def test_mini_forest_experiment_writes_every_output_in_the_schema(run):
    for name in ("results.json", "results.md", "episodes.jsonl", "conditions.png",
                 "field_figures.png", "timeline.png", "flight.mp4"):
        assert (run / name).is_file() and (run / name).stat().st_size > 0, name
    assert (run / "sweep.jsonl").read_text() == ""  # the recipe flies no d_f sweep
    assert not (run / "saliency_cfc_vs_lstm.png").exists()  # the canyon's analysis only
    results = json.loads((run / "results.json").read_text())
    assert results["schema_version"] == 1
    assert results["config"]["env_id"] == "guardian_policy/ForestTarget-v0"
    assert set(results["conditions"]) == set(CONDITIONS)
    for name, figures in results["conditions"].items():
        # 2 profiles x 2 flights; the guardian alone flies each seed once
        assert FIELD_KEYS <= set(figures) and figures["episodes"] == (2 if name == "guardian_alone" else 4)
        assert {"risk_level", "risk_ci", "crashes", "intervention_rate"} <= set(figures)
    assert {"p_risk", "p_reward", "p_max_deviation", "p_max_speed", "p_success_rate",
            "risk_difference_ci", "relative_risk", "reward_cliffs_delta", "reward_hl_shift",
            "max_deviation_cliffs_delta_ci", "max_speed_hl_shift", "success_rate_difference",
            "success_rate_ratio_ci"} <= set(results["tests"]["attention_gated_gaze"])
    assert results["paper"] == json.loads(json.dumps(PAPER_FIELD))
    assert results["attention_analysis"] is None and results["sweep"] == []
    assert results["seeds"]["values"] == [0, 1]
    for profile in results["profiles"]["pilot_alone"].values():
        assert {"max_deviation_mean", "max_speed_mean", "success_rate"} <= set(profile)
    records = _records(run)
    assert len(records) == 14 and all(r["steps"] <= MAX_TIME * 10 for r in records)
    for r in records:
        assert {"success", "max_deviation", "max_speed", "start", "season"} <= set(r)
        assert "caught" not in r  # no waypoints in the forest
    alone = results["conditions"]["pilot_alone"]
    assert alone["intervention_rate"] == 0.0 and alone["authority_kept"] == 0.0
    md = (run / "results.md").read_text()
    assert "max(d)" in md and "1.03 ± 0.55" in md and "0.86 ± 0.62" in md and "1.6e-06" in md


def test_the_summary_agrees_with_a_hand_computation_on_the_records(run):
    results = json.loads((run / "results.json").read_text())
    records = _records(run)
    by = {c: [r for r in records if r["condition"] == c] for c in CONDITIONS}
    for c, rs in by.items():
        got = results["conditions"][c]
        for key in ("max_deviation", "max_speed"):
            v = np.array([r[key] for r in rs])
            assert got[f"{key}_mean"] == pytest.approx(v.mean(), rel=1e-12)
            assert got[f"{key}_std"] == pytest.approx(v.std(ddof=1), rel=1e-9)
            lo, hi = got[f"{key}_ci"]
            assert v.min() - 1e-12 <= lo <= v.mean() + 1e-12 <= hi + 2e-12 <= v.max() + 3e-12
        successes = sum(r["success"] for r in rs)
        assert got["success_rate_count"] == successes
        assert got["success_rate"] == pytest.approx(successes / len(rs))
        assert got["crashes"] == sum(r["crash"] for r in rs)
    p = by["pilot_alone"]
    for c in CONDITIONS[1:]:
        _check_tests(results["tests"][c], by[c], p)


def _check_tests(test: dict, g: list[dict], p: list[dict]) -> None:
    for key in ("max_deviation", "max_speed"):
        x, y = [r[key] for r in g], [r[key] for r in p]
        want = 1.0 if len(set(x + y)) == 1 else mannwhitneyu(x, y, alternative="two-sided").pvalue
        assert test[f"p_{key}"] == pytest.approx(min(1.0, want))
    for key, p_key in (("success", "p_success_rate"), ("crash", "p_risk")):
        k1, k2 = sum(r[key] for r in g), sum(r[key] for r in p)
        want = fisher_exact([[k1, len(g) - k1], [k2, len(p) - k2]])[1]
        assert test[p_key] == pytest.approx(min(1.0, want))


def test_the_start_point_schedule_covers_the_four_starts_evenly(run):
    eight = [forest_reset_options(s) for s in range(8)]  # the paper's 8 flights per condition
    assert Counter(o["start"] for o in eight) == {0: 2, 1: 2, 2: 2, 3: 2}
    assert sorted(Counter(o["season"] for o in eight).values()) == [2, 3, 3]
    for first in (0, 5, 6000):  # any 4 consecutive seeds: each start once
        assert sorted(forest_reset_options(s)["start"] for s in range(first, first + 4)) == [0, 1, 2, 3]
        twelve = {tuple(forest_reset_options(s).values()) for s in range(first, first + 12)}
        assert twelve == {(k, season) for k in range(4) for season in FOREST_SEASONS}
    assert experiment_env("guardian_policy/ForestTarget-v0") is FOREST_SPEC
    assert FOREST_SPEC.options_for(7) == forest_reset_options(7)
    # the flights flew the schedule, the same start and season in every condition and profile
    for r in _records(run):
        want = forest_reset_options(r["seed"])
        assert (r["start"], r["season"]) == (want["start"], want["season"]), r


def test_the_recipe_refuses_saliency_without_f_R_and_reserved_seeds():
    with pytest.raises(RecipeError, match="attention_gated_saliency needs pilot_model"):
        parse_recipe(ExperimentConfig, [RECIPE, "--pilot_model=null",
                                        "--conditions=[pilot_alone, attention_gated_saliency]"])
    with pytest.raises(RecipeError, match="expert demonstration seeds 3000..3191"):
        parse_recipe(ExperimentConfig, [RECIPE, "--tuning.first_seed=3000"])
    with pytest.raises(RecipeError, match="validation seeds 5100..5199"):
        parse_recipe(ExperimentConfig, [RECIPE, "--first_seed=5150"])
    cfg = parse_recipe(ExperimentConfig, [RECIPE])
    assert cfg.rounds == 34 and cfg.paper_rounds == 8 and len(cfg.profiles) == 6 and cfg.control_rate == 10.0
    assert {"pilot_alone", "attention_gated_gaze", "attention_gated_saliency"} <= set(cfg.conditions)
    assert cfg.guardian == "forest_cfc" and cfg.pilot_model == "forest_pilot_intermediate"


def test_obstacle_time_to_collision_by_hand():
    p, tree = np.array([0.0, 0.0, 2.0]), np.array([[5.0, 0.0, 0.2]])
    # straight at a 0.2 m trunk 5 m ahead, drone radius 0.3: contact at 4.5 m, 3 m/s -> 1.5 s
    assert obstacle_time_to_collision(p, [3.0, 0, 0], tree, 0.3) == pytest.approx(1.5)
    assert obstacle_time_to_collision(p, [-3.0, 0, 0], tree, 0.3) == math.inf  # flying away
    assert obstacle_time_to_collision(p, [0, 3.0, 0], tree, 0.3) == math.inf  # passing it
    assert obstacle_time_to_collision(p, [3.0, 0, 0], [[0.3, 0.0, 0.2]], 0.3) == 0.0  # touching
    assert obstacle_time_to_collision(p, [3.0, 0, 0], [[5.0, 0.0, 0.0]], 0.3) == math.inf  # not at this height
    assert obstacle_time_to_collision(p, [0, 0, -1.0], np.zeros((0, 4)), 0.3, 0.1) == pytest.approx(1.9)
    gate = ObstacleTimeToCollisionGate(2.0, dt=0.1)
    info = {"position": p, "velocity": np.array([3.0, 0, 0]), "drone_radius": 0.3,
            "obstacles": np.array([[5.0, 0.0, 0.2, 0.2], [0.0, 9.0, 0.2, 0.2]]), "obstacles_num": 2}
    gate.observe([info, {**info, "velocity": np.array([0.0, 3.0, 0.0])}])
    assert gate.step(torch.zeros(2, 3, 4, 4)).tolist() == [1.0, 0.0]  # 1.5 s vs (9 - 0.5) / 3 = 2.83 s
    with pytest.raises(RuntimeError, match="observe"):
        ObstacleTimeToCollisionGate(2.0).step(torch.zeros(1, 3, 4, 4))


def test_forest_seed_ranges_merged_equal_one_run_over_both(guardian, tmp_path):
    """The schedule depends on the seed alone and merging keeps the env's figures."""
    from guardian_policy.experiment.merge import main as merge_main

    for name, first, rounds in (("a", 0, 1), ("b", 1, 1), ("all", 0, 2)):
        args = mini_args(guardian, tmp_path / name) + [
            f"--first_seed={first}", f"--rounds={rounds}", "--profiles=[novice]",
            "--conditions=[pilot_alone, risk_filter]", "--plots=false", "--video.enabled=false"]
        assert experiment_main(args) == 0
    assert merge_main([str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "merged")]) == 0
    merged = json.loads((tmp_path / "merged" / "results.json").read_text())
    whole = json.loads((tmp_path / "all" / "results.json").read_text())
    assert FIELD_KEYS <= set(merged["conditions"]["pilot_alone"]) and merged["paper"] == whole["paper"]
    # float32 networks batched 1 vs 2 flights wide may differ in the last bits; counts must not
    for key in ("conditions", "tests", "profiles", "seeds", "paper_protocol"):
        assert_close_tree(merged[key], whole[key], key)


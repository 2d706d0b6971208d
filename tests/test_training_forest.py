"""The trainer and the closed-loop evaluation on ForestTarget: a tiny run of the forest recipe
on a tiny recorded forest dataset, the forest's figures (success with a Wilson interval,
crash rate, reward, max(d), max(v)) instead of the canyon's waypoints, the validation
schedule of start points x seasons, and the canyon's figures unchanged."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from test_data_forest import record_tiny_forest

from guardian_policy.data.loading import SequenceDataset
from guardian_policy.policies import GuardianPolicy
from guardian_policy.training.config import TEST_SEEDS
from guardian_policy.training.dagger import parse_config as parse_dagger
from guardian_policy.training.dagger import plan
from guardian_policy.training.evaluation import (
    episode_options,
    evaluate_policy,
    image_key,
    make_eval_env,
    summarize,
)
from guardian_policy.training.loop import loss_mask, masked_mse, train
from guardian_policy.training.train import parse_config
from guardian_policy.utils.stats import wilson_interval

REPO = Path(__file__).resolve().parents[1]
RECIPE = REPO / "recipes" / "guardian_forest_cfc.yaml"
DAGGER = REPO / "recipes" / "dagger_forest.yaml"
FOREST = "guardian_policy/ForestTarget-v0"
FOREST_FIGURES = {"reward", "crash_rate", "success_rate", "max_deviation", "max_speed"}
RECORDING_SEEDS = range(3000, 3192)  # recipes/record_forest_expert.yaml
# the recipe, shrunk: T = 8 windows of the 12-frame flights, a narrow CfC, 8 steps of 2
# windows, one closed-loop flight of 1 s at the end
TINY = [
    "--data.seq_len=8", "--data.stride=4", "--data.burn_in=2", "--data.val_fraction=0.34",
    "--policy.hidden_size=8", "--policy.cfc_backbone_units=16", "--batch_size=2",
    "--steps=8", "--optim.warmup_steps=2", "--optim.lr=0.01", "--log_every=1",
    "--save_every=4", "--eval.every=8", "--eval.episodes=1", "--eval.val_batches=1",
    "--eval.env_kwargs={resolution: [72, 128], max_time: 1.0}", "--progress=false", "--num_threads=1",
]


@pytest.fixture(scope="module")
def forest_data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("forest_train") / "ds"
    record_tiny_forest(root)
    return root


@pytest.fixture(scope="module")
def forest_run(forest_data: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("forest_run") / "run"
    train(parse_config([str(RECIPE), *TINY, f"--data.root={forest_data}", f"--output_dir={out}"]),
          command="pytest tiny forest run")
    return out


@pytest.mark.filterwarnings("ignore:The video decoding and encoding capabilities")
def test_tiny_forest_run_lowers_the_loss_and_writes_a_loadable_checkpoint(forest_data, forest_run):
    lines = [json.loads(ln) for ln in (forest_run / "metrics.jsonl").read_text().splitlines() if ln]
    assert [r["step"] for r in lines if r["kind"] == "train"] == list(range(1, 9))
    cfg = parse_config([str(forest_run / "train_config.yaml")])
    ds = SequenceDataset(forest_data, cfg.data.seq_len, config=cfg.policy, image_name="image")
    batch = torch.utils.data.default_collate([ds[i] for i in range(len(ds))])
    torch.manual_seed(cfg.seed)
    before = GuardianPolicy(cfg.policy, write_saliency=False)
    after = GuardianPolicy.from_pretrained(forest_run / "checkpoints" / "step_000008", write_saliency=False)
    assert after.config.action_dim == 4 and after.config.image_shape == (3, 72, 128)
    with torch.no_grad():
        l0, l1 = (masked_mse(p.run(batch["observation"], None, batch["is_init"][..., 0],
                                   proprio=batch["state"])[0],
                             batch["action"], loss_mask(batch, cfg.data.burn_in)).item()
                  for p in (before, after))
    assert l1 < l0, f"loss did not fall: {l0:.4f} before training, {l1:.4f} after"

    final = json.loads((forest_run / "final_metrics.json").read_text())
    last = final["last_eval"]
    assert final["best"]["step"] == 8 and last["step"] == 8
    assert FOREST_FIGURES <= set(last) and "waypoint_fraction" not in last
    assert last["score"][0] == last["success_rate"]  # the recipe's eval.metric
    best = forest_run / "checkpoints" / json.loads((forest_run / "checkpoints/best.json").read_text())["path"]
    GuardianPolicy.from_pretrained(best)


def test_closed_loop_eval_on_a_short_forest_flight_reports_the_forest_figures(forest_run):
    policy = GuardianPolicy.from_pretrained(forest_run / "checkpoints" / "step_000008", write_saliency=False)
    schedule = [{"start": 3, "season": "winter"}]
    res = evaluate_policy(policy, [5100], env_id=FOREST, env_kwargs={"resolution": (72, 128), "max_time": 0.5},
                          reset_options=schedule)  # observation_key: the entry shaped 3x72x128
    assert FOREST_FIGURES <= set(res) and "waypoint_fraction" not in res
    ep = res["per_episode"][0]
    assert (ep["start"], ep["season"], ep["steps"]) == (3, "winter", 5)
    assert not {"caught", "total"} & set(ep)
    k = int(ep["success"])
    assert res["success_rate"] == k and res["success_rate_ci95"] == list(wilson_interval(k, 1))
    assert res["crash_rate_ci95"] == list(wilson_interval(int(ep["crash"]), 1))
    assert res["max_deviation"] == ep["max_deviation"] and res["max_speed"] == ep["max_speed"] >= 0.0
    assert res["reward"] == pytest.approx(ep["reward"])


def test_summaries_keep_the_canyon_keys_and_give_the_forest_its_own():
    canyon = [{"seed": 0, "reward": 1.0, "steps": 10, "crash": True, "crash_cause": "wall", "caught": 1,
               "total": 4, "distance": 5.0, "distracted_fraction": 0.0},
              {"seed": 1, "reward": 2.0, "steps": 20, "crash": False, "crash_cause": "", "caught": 3,
               "total": 4, "distance": 9.0, "distracted_fraction": 0.0}]
    s = summarize(canyon)
    assert list(s) == ["episodes", "seeds", "reward", "reward_ci95", "reward_std", "crash_rate",
                       "crash_rate_ci95", "waypoint_fraction", "mean_steps"]
    assert (s["waypoint_fraction"], s["crash_rate"], s["mean_steps"]) == (0.5, 0.5, 15.0)
    forest = [{"seed": 5100, "reward": 12.0, "steps": 170, "crash": False, "success": True,
               "max_deviation": 1.0, "max_speed": 2.0},
              {"seed": 5101, "reward": -8.0, "steps": 40, "crash": True, "success": False,
               "max_deviation": 3.0, "max_speed": 3.0},
              {"seed": 5102, "reward": 15.0, "steps": 200, "crash": False, "success": True,
               "max_deviation": 2.0, "max_speed": 2.5}]
    f = summarize(forest)
    assert list(f) == ["episodes", "seeds", "reward", "reward_ci95", "reward_std", "crash_rate",
                       "crash_rate_ci95", "success_rate", "success_rate_ci95", "max_deviation",
                       "max_deviation_ci95", "max_speed", "max_speed_ci95", "mean_steps"]
    assert f["success_rate"] == pytest.approx(2 / 3)
    assert f["success_rate_ci95"] == list(wilson_interval(2, 3))
    assert f["max_deviation"] == pytest.approx(2.0) and f["max_speed"] == pytest.approx(2.5)
    lo, hi = f["max_deviation_ci95"]
    assert lo == pytest.approx(2.0 - 1.96 / 3**0.5) and hi == pytest.approx(2.0 + 1.96 / 3**0.5)
    with pytest.raises(ValueError, match="records"):
        summarize([])


def test_recipe_validation_schedule_seeds_and_inputs():
    cfg = parse_config([str(RECIPE)])
    e = cfg.eval
    pairs = {(o["start"], o["season"]) for o in e.reset_options}
    assert len(e.reset_options) == 12 and len(pairs) == 12  # 4 starts x 3 seasons
    assert [episode_options(e.reset_options, i)["start"] for i in range(e.episodes)] == [0, 1, 2, 3] * 3
    assert episode_options(e.reset_options, 13) == e.reset_options[1] and episode_options([], 3) is None
    seeds = set(range(e.first_seed, e.first_seed + e.episodes))
    assert not seeds & set(RECORDING_SEEDS) and not seeds & set(TEST_SEEDS)
    assert (cfg.data.image_name, e.observation_key, e.metric) == ("image", "image", "success_rate")
    assert cfg.policy.image_shape == (3, 72, 128) and cfg.policy.fps == 10.0 and cfg.policy.action_dim == 4
    assert tuple(e.env_kwargs["resolution"]) == cfg.policy.image_shape[1:]  # validated on its own camera
    assert cfg.policy.state_indices == []  # the image alone: the chair's place is found in it


def test_dagger_rounds_fly_the_learner_on_the_envs_dagger_seeds():
    rounds = plan(parse_dagger([str(DAGGER), "--rounds=2"]))
    assert [r.round for r in rounds] == [0, 1, 2]
    for r in rounds[1:]:
        rec = r.record
        seeds = range(rec.seed, rec.seed + rec.episodes)
        assert set(seeds) <= set(range(4000, 5000))  # FOREST_SPEC's DAgger row
        assert not set(seeds) & (set(RECORDING_SEEDS) | set(TEST_SEEDS) | set(range(5100, 5200)))
        # the learner flies bursts of 1-4 s in the expert's flight, the expert labels every frame
        a = rec.augment
        assert (a.mode, a.warmup_steps, a.min_steps, a.max_steps) == ("policy", 10, 10, 40)
        assert 0.0 < a.start_probability < 0.1
        assert r.train.init_from == rounds[r.round - 1].train.output_dir
    # round 0 is the shipped recipe's cloning on the whole expert recording, validated longer
    shipped, first = parse_config([str(RECIPE)]), rounds[0].train
    assert (first.policy, first.data.seq_len, first.augment) == (shipped.policy, shipped.data.seq_len, shipped.augment)
    assert rounds[1].record.env.reset_options == first.eval.reset_options == shipped.eval.reset_options


def test_a_metric_the_env_does_not_report_fails_before_training(forest_data, tmp_path):
    out = tmp_path / "run"
    cfg = parse_config([str(RECIPE), *TINY, f"--data.root={forest_data}", f"--output_dir={out}",
                        "--eval.metric=waypoint_fraction", "--eval.env_kwargs={resolution: [9, 16]}"])
    with pytest.raises(ValueError, match="eval.metric must be a figure that .*ForestTarget.*success_rate"):
        train(cfg)
    assert not out.exists()


def test_the_image_entry_comes_from_the_policy_shape_or_the_recipe():
    env = make_eval_env(FOREST, {"resolution": (9, 16)})
    try:
        assert image_key(env, (3, 9, 16)) == "image"
        assert image_key(env, None, "image") == "image"
        with pytest.raises(ValueError, match="observation_key must be an entry"):
            image_key(env, (3, 9, 16), "raycast")
        with pytest.raises(ValueError, match="observation_key must be given"):
            image_key(env, (3, 144, 256))
    finally:
        env.close()

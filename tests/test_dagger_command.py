"""``guardian-policy dagger``: the plan of every round is the shipped pipeline's, a tiny run of
two rounds trains loadable weights and resumes by skipping its finished steps, the rounds'
seeds never meet, and bad fields are named."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from guardian_policy.policies import GuardianPolicy
from guardian_policy.recording.augment import AugmentConfig
from guardian_policy.recording.config import RecordConfig
from guardian_policy.recording.record import parse_config as parse_record
from guardian_policy.training.dagger import (
    LEARNER,
    DaggerConfig,
    dagger_seeds,
    main,
    parse_config,
    plan,
    run,
)
from guardian_policy.training.train import parse_config as parse_train
from guardian_policy.utils.recipes import RecipeError

REPO = Path(__file__).resolve().parents[1]
RECIPE = str(REPO / "recipes" / "dagger_canyon.yaml")
SMALL = str(REPO / "datasets" / "canyon_expert_small")

# --- the shipped pipeline, frozen ---

# recipes/guardian_canyon_cfc.yaml as it trained round 0 of canyon_cfc (the per-round recipes
# it was copied into, guardian_canyon_{cfc,lstm}_dagger*.yaml, changed only what OLD_ROUNDS says)
OLD_ROUND_0 = """
policy: {preset: canyon, image_shape: [3, 19, 33], head: cfc, hidden_size: 32, cfc_mode: default,
         cfc_backbone_units: 64, cfc_backbone_layers: 1, fps: 20.0, state_indices: [0, 2, 3, 6, 7, 8]}
data: {root: data_local/canyon_expert_m40, seq_len: 32, stride: 16, burn_in: 4, val_fraction: 0.1,
       split_seed: 0, num_workers: 0}
augment: {noise_std: 0.02}
optim: {lr: 0.001, weight_decay: 0.0001, warmup_steps: 50, min_lr_ratio: 0.05, grad_clip: 1.0}
eval: {every: 500, episodes: 5, first_seed: 5000, env_id: guardian_policy/CanyonRun-v0,
       env_kwargs: {mode: regular, aircraft: f16, control_rate: 20.0}, metric: reward, val_batches: 20}
output_dir: runs/guardian_canyon_cfc_m40
steps: 3000
batch_size: 32
seed: 0
log_every: 20
save_every: 250
num_threads: 1
"""
# round -> (steps, optim.ema_decay, the `guardian-policy record recipes/record_canyon_dagger.yaml`
# overrides typed for its recording); output_dir, init_from and extra_roots follow the names
OLD_ROUNDS = {
    1: (2000, 0.0, []),
    2: (2000, 0.998, ["--seed=1300", "--augment.policy=runs/guardian_canyon_cfc_m40_dagger",
                      "--dataset.root=data_local/canyon_dagger_m40_2",
                      "--dataset.repo_id=local/canyon_dagger_m40_2"]),
    **{r: (2000, 0.998, ["--workers=2", f"--seed={1100 + 100 * r}",
                         f"--augment.policy=runs/guardian_canyon_cfc_m40_dagger{r - 1}",
                         f"--dataset.root=data_local/canyon_dagger_m40_{r}",
                         f"--dataset.repo_id=local/canyon_dagger_m40_{r}"]) for r in (3, 4, 5)},
}


def old_train_config(head: str, k: int, tmp_path: Path):
    """Round ``k`` of ``head`` as the per-round recipe of the shipped pipeline said."""
    path = tmp_path / "old.yaml"
    path.write_text(OLD_ROUND_0)
    suffix = "" if k == 0 else "_dagger" if k == 1 else f"_dagger{k}"
    args = [str(path), f"--policy.head={head}", f"--output_dir=runs/guardian_canyon_{head}_m40{suffix}"]
    if k:
        steps, ema, _ = OLD_ROUNDS[k]
        before = "" if k == 1 else "_dagger" if k == 2 else f"_dagger{k - 1}"
        roots = ", ".join(f"data_local/canyon_dagger_m40_{j}" for j in range(1, k + 1))
        args += [f"--steps={steps}", f"--optim.ema_decay={ema}", f"--data.extra_roots=[{roots}]",
                 f"--init_from=runs/guardian_canyon_{head}_m40{before}"]
    return parse_train(args)


@pytest.mark.parametrize("head", ["cfc", "lstm"])
def test_every_round_is_the_shipped_pipelines(head: str, tmp_path: Path) -> None:
    """Each round's training and recording config equals, field by field, what the shipped
    per-round recipe and the typed recording command gave (the LSTM's DAgger flights are the
    CfC's)."""
    rounds = plan(parse_config([RECIPE, f"--train.policy.head={head}"]))
    assert [r.round for r in rounds] == list(range(6))
    for rnd in rounds:
        assert dataclasses.asdict(rnd.train) == dataclasses.asdict(old_train_config(head, rnd.round, tmp_path))
        if rnd.round:
            old = parse_record([str(REPO / "recipes" / "record_canyon_dagger.yaml"), *OLD_ROUNDS[rnd.round][2]])
            assert dataclasses.asdict(rnd.record) == dataclasses.asdict(old), rnd.round
        else:
            assert rnd.record is None


# --- a tiny run ---

TINY = [
    "--rounds=2", f"--train.data.root={SMALL}", "--train.data.seq_len=8", "--train.data.stride=8",
    "--train.data.burn_in=2", "--train.policy.hidden_size=8", "--train.policy.cfc_backbone_units=16",
    "--train.batch_size=4", "--train.optim.warmup_steps=0", "--train.log_every=1",
    "--train.progress=false", "--train.eval.episodes=0", "--train.eval.val_batches=1",
    "--train.steps=3", "--train.save_every=2", "--record.episodes=2", "--record.progress=false",
    "--record.env.kwargs={mode: regular, aircraft: f16, control_rate: 20.0, max_steps: 30}",
    "--record.augment.warmup_steps=0", "--record.augment.start_probability=0.2",
    "--record.augment.min_steps=3", "--record.augment.max_steps=6",
    "--round_overrides={1: [--train.steps=2], 2: [--train.optim.ema_decay=0.5]}",
]


def tiny(root: Path, *more: str) -> list[str]:
    return [RECIPE, *TINY, f"--output_root={root / 'runs'}", f"--recordings={root / 'data' / 'dagger'}",
            *more]


@pytest.fixture(scope="module")
def tiny_dagger(tmp_path_factory) -> tuple[Path, list[dict]]:
    root = tmp_path_factory.mktemp("dagger")
    return root, run(parse_config(tiny(root)), command="pytest tiny dagger")


def test_two_rounds_record_train_and_give_loadable_weights(tiny_dagger) -> None:
    root, steps = tiny_dagger
    runs = root / "runs"
    assert [(s["round"], s["step"], s["status"]) for s in steps] == [
        (0, "train", "ran"), (1, "record", "ran"), (1, "train", "ran"), (2, "record", "ran"),
        (2, "train", "ran")]
    policy = GuardianPolicy.from_pretrained(runs / "guardian_canyon_cfc_m40_dagger2")
    assert policy.config.head == "cfc" and policy.config.hidden_size == 8
    saved = parse_train([str(runs / "guardian_canyon_cfc_m40_dagger2" / "train_config.yaml")])
    assert saved.init_from == str(runs / "guardian_canyon_cfc_m40_dagger")
    assert saved.data.extra_roots == [str(root / "data" / f"dagger_{k}") for k in (1, 2)]
    assert (saved.steps, saved.optim.ema_decay) == (2, 0.5)
    for k, first in ((1, 1200), (2, 1300)):
        rec = json.loads((root / "data" / f"dagger_{k}" / "meta" / "guardian_recording.json").read_text())
        assert rec["seeds"] == [first, first + 1]
        learner = "guardian_canyon_cfc_m40" + ("" if k == 1 else "_dagger")
        assert rec["config"]["augment"]["policy"] == str(runs / learner)
    info = json.loads((runs / "guardian_canyon_cfc_m40_dagger2" / "run_info.json").read_text())
    assert info["commands"] == ["pytest tiny dagger  # round 2"]


def test_a_rerun_skips_finished_steps_and_resumes_the_unfinished(tiny_dagger, capsys) -> None:
    root, _ = tiny_dagger
    last = root / "runs" / "guardian_canyon_cfc_m40_dagger2"
    weights = (last / "checkpoints" / "step_000002" / "model.safetensors").read_bytes()
    (last / "final_metrics.json").unlink()  # killed after its last checkpoint
    steps = run(parse_config(tiny(root)))
    assert [s["status"] for s in steps] == ["done"] * 4 + ["ran"]
    err = capsys.readouterr().err
    assert err.count("done, skipped") == 4 and "resuming" in err
    assert (last / "final_metrics.json").is_file()
    assert (last / "checkpoints" / "step_000002" / "model.safetensors").read_bytes() == weights
    # the LSTM shares the CfC's recordings: they are found done, its trainings are to do
    lstm = run(parse_config(tiny(root, "--train.policy.head=lstm", "--dry_run")))
    assert [(s["step"], s["status"]) for s in lstm] == [
        ("train", "planned"), ("record", "done"), ("train", "planned"), ("record", "done"),
        ("train", "planned")]
    assert not (root / "runs" / "guardian_canyon_lstm_m40").exists()


def test_a_folder_of_another_config_is_refused(tiny_dagger) -> None:
    root, _ = tiny_dagger
    with pytest.raises(FileExistsError, match=r"guardian_canyon_cfc_m40 holds a run of another config "
                                              r"\(steps: 3 there, 4 here\)"):
        run(parse_config(tiny(root, "--train.steps=4")))
    with pytest.raises(FileExistsError, match="augment.start_probability"):
        run(parse_config(tiny(root, "--record.augment.start_probability=0.3")))


# --- seeds ---


def dagger_config(**kw) -> DaggerConfig:
    episodes = kw.pop("episodes", 60)
    record = RecordConfig(episodes=episodes,
                          augment=AugmentConfig(enabled=True, mode="policy", policy=LEARNER))
    return DaggerConfig(record=record, **kw)


@settings(max_examples=60, deadline=None)
@given(st.integers(1200, 1999), st.integers(1, 150), st.integers(1, 150), st.integers(0, 12))
def test_round_seeds_never_meet_and_stay_reserved(first: int, per_round: int, episodes: int, rounds: int) -> None:
    [allowed] = dagger_seeds("guardian_policy/CanyonRun-v0")  # the EnvSpec's DAgger row
    assert allowed == range(1200, 2000)
    kw = dict(first_seed=first, seeds_per_round=per_round, episodes=episodes, rounds=rounds)
    last = first + per_round * (rounds - 1) + episodes - 1
    if episodes > per_round:
        with pytest.raises(ValueError, match="record.episodes"):
            dagger_config(**kw)
    elif rounds and last >= allowed.stop:
        with pytest.raises(ValueError, match="first_seed, seeds_per_round and rounds"):
            dagger_config(**kw)
    else:
        cfg = dagger_config(**kw)
        seen: set[int] = set()
        for k in range(1, rounds + 1):
            seeds = set(cfg.round_seeds(k))
            assert len(seeds) == episodes and not seeds & seen and seeds <= set(allowed)
            seen |= seeds


def test_the_recipes_rounds_fit_the_reserved_range() -> None:
    """Eight rounds of 60 flights fit CanyonRun's DAgger seeds 1200..1999 (the EnvSpec's row,
    which is the seeds table's); a ninth would leave them."""
    import guardian_policy.training.config as training_config

    seeds = [s for k in range(1, 9) for s in parse_config([RECIPE, "--rounds=8"]).round_seeds(k)]
    assert len(seeds) == len(set(seeds)) == 8 * 60 and min(seeds) == 1200 and max(seeds) < 2000
    with pytest.raises(RecipeError, match="Got seeds 1200..2059"):
        parse_config([RECIPE, "--rounds=9"])
    assert "1200 .. 1999       CanyonRun DAgger" in training_config.__doc__


# --- errors ---


@pytest.mark.parametrize(("override", "field"), [
    ("--rounds=-1", "rounds must be >= 0"),
    ("--record.seed=1300", "record.seed is set by each round"),
    ("--record.dataset.root=data_local/x", "record.dataset.root is set by each round"),
    ("--train.output_dir=runs/x", "train.output_dir is set by each round"),
    ("--record.augment.mode=action", "record.augment must fly the learner"),
    ("--record.episodes=101", "record.episodes must be <= seeds_per_round=100"),
    ("--first_seed=50", "first_seed"),
    ("--name=guardian_{heads}", "name may hold the placeholder {head} only"),
    ("--name=a/b", "name must be a folder name"),
    ("--round_overrides={2: [--train.init_from=runs/x]}", r"round_overrides\[2\] must not set train.init_from"),
    ("--round_overrides={2: [--steps=3]}", r"round_overrides\[2\] entries must be --train.a.b=value"),
    ("--round_overrides={x: [--train.steps=3]}", "round_overrides"),
])
def test_bad_fields_are_named(override: str, field: str) -> None:
    with pytest.raises(RecipeError, match=field):
        parse_config([RECIPE, override])


def test_bad_override_in_a_round_and_the_command_line(tmp_path: Path, capsys) -> None:
    cfg = parse_config([RECIPE, "--round_overrides={2: [--train.optim.lrr=0.1]}"])
    with pytest.raises(RecipeError, match=r"round_overrides up to round 2: .*--optim.lrr"):
        plan(cfg)
    assert main([RECIPE, "--nme=x"]) == 2
    assert "--nme=x" in capsys.readouterr().err
    assert main([]) == 2
    # a learner that has not been trained is named before anything is recorded
    assert main([RECIPE, *TINY, f"--output_root={tmp_path}", f"--recordings={tmp_path / 'd'}",
                 "--learner=other_run"]) == 2
    assert "learner: recording 1 is flown by" in capsys.readouterr().err
    assert not (tmp_path / "d_1").exists()


def test_the_recipe_holds_the_record_recipes_recording() -> None:
    """The dagger recipe's recording is recipes/record_canyon_dagger.yaml's but for what each
    round sets."""
    ours = yaml.safe_load(Path(RECIPE).read_text())["record"]
    theirs = yaml.safe_load((REPO / "recipes" / "record_canyon_dagger.yaml").read_text())
    for key in ("seed",):
        theirs.pop(key)
    for key in ("root", "repo_id"):
        theirs["dataset"].pop(key)
    theirs["augment"]["policy"] = LEARNER
    assert ours == theirs

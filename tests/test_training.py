"""Behaviour-cloning trainer: a tiny run, resume after a kill, export, config errors."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from guardian_policy.data.loading import SequenceDataset
from guardian_policy.policies import GuardianPolicy
from guardian_policy.training.augment import augment_images
from guardian_policy.training.config import AugmentConfig, EvalConfig
from guardian_policy.training.export import export_pretrained
from guardian_policy.training.loop import loss_mask, loss_weights, masked_mse, train, warmup_cosine
from guardian_policy.training.sampling import StepBatchSampler, global_batch
from guardian_policy.training.train import RecipeError, main, parse_config

REPO = Path(__file__).resolve().parents[1]
SMALL = str(REPO / "datasets" / "canyon_expert_small")
# a small, fast run: T = 8 windows, hidden size 8, no closed-loop flights unless asked
TINY = [
    f"--data.root={SMALL}", "--data.seq_len=8", "--data.stride=8", "--data.burn_in=2",
    "--policy.hidden_size=8", "--policy.cfc_backbone_units=16", "--batch_size=4",
    "--optim.warmup_steps=2", "--optim.lr=0.003", "--log_every=1", "--progress=false",
    "--eval.episodes=0", "--eval.val_batches=2", "--num_threads=1",
]


def losses(run_dir: Path) -> dict[int, float]:
    lines = [json.loads(ln) for ln in (run_dir / "metrics.jsonl").read_text().splitlines() if ln]
    return {r["step"]: r["loss"] for r in lines if r["kind"] == "train"}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tiny") / "run"
    cfg = parse_config([*TINY, "--steps=40", "--batch_size=8", "--optim.lr=0.01",
                        "--save_every=20", "--eval.every=40",
                        "--eval.episodes=1", "--eval.env_kwargs={max_steps: 15}",
                        f"--output_dir={out}"])
    train(cfg, command="pytest tiny run")
    return out


def test_tiny_run_lowers_loss_and_writes_a_loadable_checkpoint(tiny_run: Path) -> None:
    assert sorted(losses(tiny_run)) == list(range(1, 41))
    # the loss on fixed windows, before (the seed's initial weights) and after training
    cfg = parse_config([str(tiny_run / "train_config.yaml")])
    ds = SequenceDataset(SMALL, cfg.data.seq_len)
    batch = torch.utils.data.default_collate([ds[i] for i in range(0, len(ds), 4)])
    torch.manual_seed(cfg.seed)
    before = GuardianPolicy(cfg.policy, write_saliency=False)
    after = GuardianPolicy.from_pretrained(tiny_run / "checkpoints" / "step_000040",
                                           write_saliency=False)
    with torch.no_grad():
        l0, l1 = (masked_mse(p.run(batch["observation"], None, batch["is_init"][..., 0])[0],
                             batch["action"], loss_mask(batch, cfg.data.burn_in)).item()
                  for p in (before, after))
    assert l1 < 0.9 * l0, f"loss did not fall: {l0:.4f} before training, {l1:.4f} after"
    for name in ("train_config.yaml", "dataset_fingerprint.json", "final_metrics.json", "run_info.json"):
        assert (tiny_run / name).is_file(), name
    assert any((tiny_run / "tb").iterdir())
    fingerprint = json.loads((tiny_run / "dataset_fingerprint.json").read_text())
    assert fingerprint["files"] and len(fingerprint["fingerprint"]) == 64
    final = json.loads((tiny_run / "final_metrics.json").read_text())
    assert final["steps"] == 40 and final["best"]["step"] == 40
    assert {"reward", "crash_rate", "waypoint_fraction"} <= set(final["last_eval"])
    best = tiny_run / "checkpoints" / json.loads((tiny_run / "checkpoints/best.json").read_text())["path"]
    assert (best / "train_config.yaml").is_file()
    policy = GuardianPolicy.from_pretrained(best)
    action, _, saliency = policy.run(torch.rand(1, 3, 3, 19, 33))
    assert action.shape == (1, 3, 2) and saliency.shape == (1, 3, 19, 33)


def test_export_writes_a_shipped_policy_folder(tiny_run: Path, tmp_path: Path) -> None:
    out = export_pretrained(tiny_run, "tiny_cfc", destination=tmp_path)
    assert sorted(p.name for p in out.iterdir()) == [
        "config.json", "model.safetensors", "training_summary.json"]
    summary = json.loads((out / "training_summary.json").read_text())
    assert summary["commands"] == ["pytest tiny run"] and summary["steps"] == 40
    assert summary["dataset"]["fingerprint"] and summary["wall_s"] > 0
    assert summary["validation_closed_loop"]["step"] == 40
    GuardianPolicy.from_pretrained(out)
    with pytest.raises(ValueError, match="name"):
        export_pretrained(tiny_run, "../evil", destination=tmp_path)


def test_the_export_command_writes_into_a_folder_of_ones_own(tiny_run: Path, tmp_path: Path) -> None:
    from guardian_policy.training.export import main as export_main

    out = export_main([str(tiny_run), "my_guardian", "--destination", str(tmp_path / "my_env")])
    assert out == tmp_path / "my_env" / "my_guardian"
    reloaded = GuardianPolicy.from_pretrained(out)
    original = GuardianPolicy.from_pretrained(export_pretrained(tiny_run, "again", destination=tmp_path))
    for (name, a), (_, b) in zip(reloaded.state_dict().items(), original.state_dict().items(), strict=True):
        assert torch.equal(a, b), name


def test_the_export_keeps_each_rounds_held_out_figures_for_the_card(tiny_run: Path, tmp_path: Path) -> None:
    from guardian_policy.policies.hub import folder_model_card
    from guardian_policy.training.export import main as export_main

    def evaluation(policy: str, success: float, crash: float) -> Path:
        f = tmp_path / f"{Path(policy).name}.json"
        f.write_text(json.dumps({"policy": policy, "episodes": 48, "seeds": list(range(48)),
                                 "success_rate": success, "success_rate_ci95": [0.0, 1.0],
                                 "crash_rate": crash, "crash_rate_ci95": [0.0, 1.0], "reward": 1.0,
                                 "env": {"env_id": "guardian_policy/CanyonRun-v0", "env_kwargs": {}}}))
        return f

    rounds = [evaluation("runs/r0", 0.25, 0.75), evaluation("runs/r1", 0.5, 0.5)]
    out = export_main([str(tiny_run), "rounds", "--destination", str(tmp_path / "shipped"),
                       "--test-json", str(evaluation("runs/r2", 0.875, 0.125)),
                       "--rounds-json", *map(str, rounds)])
    summary = json.loads((out / "training_summary.json").read_text())
    assert [r["policy"] for r in summary["rounds"]] == ["runs/r0", "runs/r1"]
    assert [r["success_rate"] for r in summary["rounds"]] == [0.25, 0.5]
    card = folder_model_card(out)
    table = card.split("## Training rounds", 1)[1].split("##", 1)[0]
    assert "| 0 | `runs/r0` | 48 | 25.0% | 75.0% |" in table
    assert "| 2 | `runs/r2` (this policy) | 48 | 87.5% | 12.5% |" in table
    with pytest.raises(SystemExit):  # a table of rounds ends with the exported one's figures
        export_main([str(tiny_run), "rounds", "--destination", str(tmp_path / "x"),
                     "--rounds-json", str(rounds[0])])


def kill_training_after(args: list[str], run_dir: Path, step: int, hf_cache: Path) -> None:
    """Start ``guardian-policy train ARGS --output_dir=RUN_DIR`` in a process and SIGKILL it
    once its last checkpoint is at ``step`` or later (within 60 s)."""
    # the subprocess does not get conftest's private datasets cache: give it one of its own
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1", "HF_DATASETS_CACHE": str(hf_cache)}
    cmd = [sys.executable, "-m", "guardian_policy.training.train", *args, f"--output_dir={run_dir}"]
    proc = subprocess.Popen(cmd, env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    last, deadline = run_dir / "checkpoints" / "last.json", time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if last.is_file() and json.loads(last.read_text())["step"] >= step:
            break
        time.sleep(0.02)
    was_running = proc.poll() is None
    proc.send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=30)
    assert was_running, f"the run ended before it could be killed: {err.decode()[-2000:]}"


def test_resume_after_kill_reproduces_the_loss_curve(tmp_path: Path) -> None:
    common = [*TINY, "--steps=30", "--save_every=3", "--eval.every=0", "--eval.val_batches=1"]
    unbroken, killed = tmp_path / "unbroken", tmp_path / "killed"
    train(parse_config([*common, f"--output_dir={unbroken}"]))

    kill_training_after(common, killed, 9, tmp_path / "hf_cache")
    stopped_at = json.loads((killed / "checkpoints" / "last.json").read_text())["step"]
    assert 9 <= stopped_at < 30

    assert main([*common, f"--output_dir={killed}", "--resume"]) == 0
    a, b = losses(unbroken), losses(killed)
    assert sorted(a) == sorted(b) == list(range(1, 31))
    diff = max(abs(a[s] - b[s]) for s in a)
    assert diff <= 1e-6, f"resumed curve differs by {diff} (killed after step {stopped_at})"


def test_bad_recipe_field_names_it(tmp_path: Path, capsys) -> None:
    recipe = tmp_path / "bad.yaml"
    recipe.write_text("policy:\n  head: cfc\n  hiden_size: 8\nsteps: 3\n")
    with pytest.raises(RecipeError, match="hiden_size"):
        parse_config([str(recipe)])
    assert main([str(recipe)]) == 2
    assert "hiden_size" in capsys.readouterr().err
    with pytest.raises(RecipeError, match="--optim.lrr"):
        parse_config(["--optim.lrr=0.1"])
    with pytest.raises(ValueError, match="data.burn_in"):
        parse_config(["--data.seq_len=4", "--data.burn_in=4"])
    with pytest.raises(ValueError, match="eval.first_seed"):
        EvalConfig(first_seed=50)  # would overlap the held-out test seeds 0..99
    with pytest.raises(FileNotFoundError, match="RECIPE"):
        parse_config(["no_such_recipe.yaml"])


def test_existing_run_needs_resume_or_overwrite(tiny_run: Path) -> None:
    with pytest.raises(FileExistsError, match="--resume"):
        train(parse_config([*TINY, "--steps=1", f"--output_dir={tiny_run}"]))


def test_recipes_parse() -> None:
    from guardian_policy.training.dagger import parse_config as parse_dagger
    from guardian_policy.training.dagger import plan

    for name in ("pilot_imitation_canyon", "guardian_forest_cfc"):
        cfg = parse_config([str(REPO / "recipes" / f"{name}.yaml")])
        assert cfg.eval.first_seed >= 100 and cfg.steps > 0
    for name in ("dagger_forest", "dagger_canyon"):
        for rnd in plan(parse_dagger([str(REPO / "recipes" / f"{name}.yaml")])):
            assert rnd.train.eval.first_seed >= 100 and rnd.train.steps > 0
    # every round of the paper's comparison: same data, budget and optimizer, only the head differs
    recipe = str(REPO / "recipes" / "dagger_canyon.yaml")
    cfcs, lstms = (plan(parse_dagger([recipe, f"--train.policy.head={h}"])) for h in ("cfc", "lstm"))
    previous = None
    for c_round, l_round in zip(cfcs, lstms, strict=True):
        cfc, lstm = c_round.train, l_round.train
        assert cfc.eval.first_seed >= 100 and cfc.steps > 0
        assert (cfc.policy.head, lstm.policy.head) == ("cfc", "lstm")
        assert (cfc.steps, cfc.batch_size, cfc.data, cfc.optim, cfc.augment, cfc.eval) == (
            lstm.steps, lstm.batch_size, lstm.data, lstm.optim, lstm.augment, lstm.eval)
        assert c_round.record == l_round.record  # the DAgger flights are the CfC's for both
        # each DAgger round continues the previous round on its data plus one new recording
        if previous is not None:
            assert (cfc.init_from, lstm.init_from) == (previous[0].output_dir, previous[1].output_dir)
            assert cfc.data.root == previous[0].data.root
            assert cfc.data.extra_roots[:-1] == previous[0].data.extra_roots
            assert cfc.data.extra_roots[-1] == c_round.record.dataset.root
            assert cfc.data.extra_roots[-1] not in (cfc.data.root, *previous[0].data.extra_roots)
        previous = (cfc, lstm)


def test_pieces() -> None:
    f = warmup_cosine(10, 110, 0.1)
    assert f(0) == pytest.approx(0.1) and f(9) == pytest.approx(1.0)
    assert f(60) == pytest.approx(0.55) and f(110) == pytest.approx(0.1)
    pred, target = torch.zeros(2, 3, 2), torch.ones(2, 3, 2)
    target[:, 2] = 100.0  # padding frames must not count
    mask = torch.tensor([[True, True, False], [True, True, False]])
    assert masked_mse(pred, target, mask).item() == pytest.approx(1.0)
    # two processes draw exactly the single process's batch between them
    whole = global_batch(10, 4, seed=3, step=7)
    shards = [next(iter(StepBatchSampler(10, 4, 3, 8, start_step=7, rank=r, world_size=2)))
              for r in range(2)]
    assert sorted(shards[0] + shards[1]) == sorted(whole)
    obs = torch.rand(2, 3, 3, 5, 7)
    cfg = AugmentConfig(noise_std=0.5, brightness=0.3, contrast=0.3, saturation=0.3)
    a = augment_images(obs, cfg, torch.Generator().manual_seed(1), rgb=True)
    b = augment_images(obs, cfg, torch.Generator().manual_seed(1), rgb=True)
    assert torch.equal(a, b) and 0.0 <= a.min() and a.max() <= 1.0 and not torch.equal(a, obs)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.0, 10.0), st.integers(0, 3))
def test_label_magnitude_weights_give_the_weighted_mean(seed: int, alpha: float, burn_in: int) -> None:
    g = torch.Generator().manual_seed(seed)
    low, high = torch.tensor([-1.0, 0.0]), torch.tensor([1.0, 4.0])
    action = low + (high - low) * torch.rand(3, 5, 2, generator=g)
    batch = {"action": action, "mask": torch.rand(3, 5, generator=g) > 0.3}
    pred = torch.randn(3, 5, 2, generator=g)
    w = loss_weights(batch, burn_in, alpha, low, high)
    mask = loss_mask(batch, burn_in)
    # frame by frame: 1 + alpha * the label's largest distance from mid-range, in half-ranges
    for b in range(3):
        for t in range(5):
            m = max(abs(float(action[b, t, 0])), abs(float(action[b, t, 1]) - 2.0) / 2.0)
            expect = (1.0 + alpha * m) if bool(mask[b, t]) else 0.0
            assert float(w[b, t]) == pytest.approx(expect, rel=1e-5, abs=1e-6)
    per_frame = (pred - action).pow(2).mean(-1)
    kept = [(float(w[b, t]), float(per_frame[b, t])) for b in range(3) for t in range(5) if mask[b, t]]
    if kept:
        expect = sum(wi * x for wi, x in kept) / sum(wi for wi, _ in kept)
        assert masked_mse(pred, action, w).item() == pytest.approx(max(expect, 0.0), rel=1e-4)
    if alpha == 0.0:  # the plain mask, the loss bit for bit the unweighted one
        assert w.dtype == torch.bool and torch.equal(w, mask)


def test_ema_is_the_moving_average_of_the_training_weights_and_resumes(tmp_path: Path) -> None:
    from safetensors.torch import load_file

    common = [*TINY, "--steps=6", "--save_every=1", "--keep_last=10", "--eval.every=0",
              "--eval.val_batches=1"]
    plain, ema_run = tmp_path / "plain", tmp_path / "ema"
    train(parse_config([*common, f"--output_dir={plain}"]))
    train(parse_config([*common, "--optim.ema_decay=0.7", f"--output_dir={ema_run}"]))
    # the EMA does not touch training: same loss curve, same training weights
    assert losses(plain) == losses(ema_run)
    step_dir = lambda run, k: run / "checkpoints" / f"step_{k:06d}"  # noqa: E731
    state = torch.load(step_dir(ema_run, 6) / "training_state.pt", weights_only=True)
    for k, v in load_file(str(step_dir(plain, 6) / "model.safetensors")).items():
        assert torch.equal(state["train_weights"][k], v), k
    # the recursion by hand from the plain run's weights at every step, starting at the seed's
    torch.manual_seed(0)
    cfg = parse_config([*common, f"--output_dir={plain}"])
    avg = {k: v.clone() for k, v in GuardianPolicy(cfg.policy, write_saliency=False).state_dict().items()}
    for k_step in range(1, 7):
        w = load_file(str(step_dir(plain, k_step) / "model.safetensors"))
        avg = {k: (0.7 * avg[k] + 0.3 * w[k]) if w[k].is_floating_point() else w[k] for k in avg}
        saved = load_file(str(step_dir(ema_run, k_step) / "model.safetensors"))
        for k in avg:
            torch.testing.assert_close(saved[k], avg[k], rtol=1e-5, atol=1e-6)
    # a resume from step 3 continues both the weights and their average exactly
    resumed = tmp_path / "resumed"
    shutil.copytree(ema_run, resumed)
    for k_step in (4, 5, 6):
        shutil.rmtree(step_dir(resumed, k_step))
    (resumed / "checkpoints" / "last.json").write_text(json.dumps({"step": 3, "path": "step_000003"}))
    train(parse_config([*common, "--optim.ema_decay=0.7", f"--output_dir={resumed}", "--resume"]))
    for k, v in load_file(str(step_dir(ema_run, 6) / "model.safetensors")).items():
        torch.testing.assert_close(load_file(str(step_dir(resumed, 6) / "model.safetensors"))[k], v,
                                   rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match="ema_decay"):  # resuming an EMA run without its EMA
        train(parse_config([*common, f"--output_dir={resumed}", "--resume"]))


def test_evaluation_flies_a_policy_on_its_own_env(tiny_run: Path) -> None:
    """A run folder is flown on its recipe's validation env (here 15-step episodes), a
    shipped policy on its held-out test's env, unless the command line names another."""
    from guardian_policy.training.evaluation import main as evaluate_main
    from guardian_policy.training.evaluation import policy_env

    own = policy_env(str(tiny_run))
    assert own == {"env_id": "guardian_policy/CanyonRun-v0", "env_kwargs": {"max_steps": 15},
                   "reset_options": None}
    shipped = json.loads((REPO / "guardian_policy/pretrained/canyon_cfc/training_summary.json")
                         .read_text())["test_closed_loop"]["env"]
    assert policy_env("canyon_cfc")["env_kwargs"] == shipped["env_kwargs"]
    out = evaluate_main([str(tiny_run), "--episodes", "1", "--first-seed", "5000"])
    assert out["env"]["env_kwargs"] == {"max_steps": 15} and out["mean_steps"] <= 15
    out = evaluate_main([str(tiny_run), "--episodes", "1", "--first-seed", "5000",
                         "--env-kwargs", '{"max_steps": 7}'])
    assert out["env"]["env_kwargs"] == {"max_steps": 7} and out["mean_steps"] <= 7

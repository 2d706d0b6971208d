"""DAgger: the learner flies the augmentation bursts while the expert labels, datasets of
several rounds join, a run starts from a saved policy, a run folder loads as its best
checkpoint."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from guardian_policy.data.loading import SequenceDataset, concat_frames, load_frames, open_dataset
from guardian_policy.data.metadata import read_episode_meta
from guardian_policy.pilots import NetworkPilot, make_pilot, reset_pilot
from guardian_policy.policies import GuardianPolicy
from guardian_policy.policies.modeling_guardian import resolve_pretrained
from guardian_policy.recording.augment import AugmentConfig, Perturber
from guardian_policy.training.checkpoint import dataset_fingerprint, datasets_fingerprint
from guardian_policy.training.loop import train
from guardian_policy.training.train import parse_config

REPO = Path(__file__).resolve().parents[1]
SMALL = str(REPO / "datasets" / "canyon_expert_small")
DAGGER = str(REPO / "recipes" / "record_canyon_dagger.yaml")
# a tiny, fast run (as in test_training.py): T = 8 windows, hidden size 8, no flights
TINY = [
    f"--data.root={SMALL}", "--data.seq_len=8", "--data.stride=8", "--data.burn_in=2",
    "--policy.hidden_size=8", "--policy.cfc_backbone_units=16", "--batch_size=4",
    "--optim.warmup_steps=0", "--log_every=1", "--progress=false",
    "--eval.episodes=0", "--eval.val_batches=1", "--num_threads=1",
]
NO_LEARNING = "--optim.lr=1e-12"  # optim.lr must be positive; one Adam step moves <= ~lr


def weights(policy: GuardianPolicy) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in policy.state_dict().items()}


def max_weight_difference(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> float:
    assert sorted(a) == sorted(b)
    return max(float((a[k].float() - b[k].float()).abs().max()) for k in a if a[k].numel())


@pytest.fixture(scope="module")
def learner(tmp_path_factory) -> Path:
    """A saved random policy of the TINY architecture (3x19x33 raycast images)."""
    torch.manual_seed(1234)  # not the run's seed: init_from must be visible in the weights
    return GuardianPolicy(parse_config(TINY).policy).save_pretrained(
        tmp_path_factory.mktemp("learner") / "policy")


def reference_pilot(policy: Path) -> NetworkPilot:
    return NetworkPilot(GuardianPolicy.from_pretrained(policy, write_saliency=False).eval())


# --- augment.mode=policy ---


def test_policy_bursts_apply_the_learners_clipped_action(learner: Path) -> None:
    """The learner steps on every frame (its recurrent state follows the whole flight, as
    a NetworkPilot stepped on every frame does) and flies the bursts; outside them the
    label flies. Bursts are a function of the seed."""
    low, high = np.array([-0.05, -1.0], np.float32), np.array([0.05, 1.0], np.float32)
    cfg = AugmentConfig(enabled=True, mode="policy", policy=str(learner), start_probability=0.3,
                        warmup_steps=3, min_steps=2, max_steps=4)
    perturber, reference = Perturber(cfg, low, high), reference_pilot(learner)
    rng = np.random.default_rng(0)
    flags = []
    for seed in (5, 6, 5):  # a second reset must restart the learner's state
        perturber.reset(seed)
        reference.reset(seed)
        flags.append([])
        for step in range(40):
            obs = {"raycast": rng.random((3, 19, 33), dtype=np.float32),
                   "state": rng.standard_normal(9).astype(np.float32)}
            label = rng.uniform(-1, 1, 2).astype(np.float32)
            applied, perturbed = perturber(step, label, obs, {})
            expected = np.clip(reference.act(obs, {}), low, high)
            flags[-1].append(perturbed)
            if perturbed:
                np.testing.assert_array_equal(applied, expected)
                assert applied.dtype == np.float32
            else:
                np.testing.assert_array_equal(applied, label)
        pert = np.array(flags[-1])
        assert pert.any() and (~pert).any() and not pert[:3].any()  # warmup_steps=3
    assert flags[0] == flags[2] != flags[1]  # the bursts follow the seed


def test_policy_mode_needs_a_policy_and_the_observation(learner: Path) -> None:
    with pytest.raises(ValueError, match="augment.policy"):
        AugmentConfig(enabled=True, mode="policy")
    cfg = AugmentConfig(enabled=True, mode="policy", policy=str(learner), start_probability=1.0,
                        warmup_steps=0)
    perturber = Perturber(cfg, -np.ones(2, np.float32), np.ones(2, np.float32))
    perturber.reset(0)
    with pytest.raises(ValueError, match="observation"):
        perturber(0, np.zeros(2, np.float32))


def test_policy_mode_reads_the_recordings_image_key(tmp_path: Path) -> None:
    from guardian_policy.recording.recorder import record_to
    from guardian_policy.recording.toy import toy_record_config

    policy = GuardianPolicy(parse_config([*TINY, "--policy.image_shape=[3, 12, 16]"]).policy)
    cfg = toy_record_config(str(tmp_path / "toy"), episodes=1, max_steps=5)
    cfg.augment = AugmentConfig(enabled=True, mode="policy", start_probability=1.0, warmup_steps=0,
                                policy=str(policy.save_pretrained(tmp_path / "policy")))
    assert record_to(cfg, tmp_path / "toy", [0]).frames == 5


def test_dagger_recording_expert_labels_learner_flies(learner: Path, tmp_path: Path) -> None:
    """Two short canyon episodes from the DAgger recipe: re-flying each from its seed with
    the recorded applied actions, the expert's action is the label on every frame, and the
    applied action is the learner's (stepped on every frame) on the perturbed ones."""
    from guardian_policy.recording.record import parse_config as parse_record
    from guardian_policy.recording.record import run as record

    root = tmp_path / "dagger"
    cfg = parse_record([DAGGER, f"--augment.policy={learner}", f"--dataset.root={root}",
                        "--episodes=2", "--seed=1300", "--env.kwargs={max_steps: 30}",
                        "--augment.warmup_steps=0", "--augment.start_probability=0.2",
                        "--augment.min_steps=3", "--augment.max_steps=6", "--progress=false"])
    assert cfg.augment.mode == "policy" and cfg.pilot.name == "expert"
    assert record(cfg).frames == 60
    cols = open_dataset(root).hf_dataset.with_format("numpy")[:]
    pert = cols["perturbed"].astype(bool).reshape(-1)
    assert 0 < pert.sum() < len(pert)
    label, applied = cols["action"], cols["complementary_info.applied_action"]
    np.testing.assert_array_equal(label[~pert], applied[~pert])
    assert (np.abs(label[pert] - applied[pert]).max(axis=1) > 0).any()
    low, high = np.array([-1.0, -1.0], np.float32), np.array([1.0, 1.0], np.float32)
    assert (applied >= low).all() and (applied <= high).all()

    for meta in read_episode_meta(root):
        rows = np.flatnonzero(cols["episode_index"] == meta["episode_index"])
        env = gym.make(meta["env"]["id"], **meta["env"]["kwargs"])
        expert, reference = make_pilot("expert", env), reference_pilot(learner)
        obs, info = env.reset(seed=meta["seed"])
        reset_pilot(expert, meta["seed"])
        reference.reset(meta["seed"])
        for r in rows:
            np.testing.assert_array_equal(cols["complementary_info.raycast_float"][r], obs["raycast"])
            np.testing.assert_array_equal(label[r], np.asarray(expert.act(obs, info), np.float32))
            learned = np.clip(reference.act(obs, info), low, high)
            if pert[r]:
                np.testing.assert_array_equal(applied[r], learned)
            obs, _, _, _, info = env.step(applied[r])
        env.close()


# --- joining datasets ---


@pytest.fixture(scope="module")
def small_frames():
    return load_frames(SMALL)


def test_concat_frames_renumbers_episodes_and_keeps_rows(small_frames) -> None:
    src = small_frames
    n = len(src.episodes)
    joined = concat_frames([src, src])
    assert sorted(joined.episodes) == list(range(2 * n))
    assert set(joined.columns) == set(src.columns) and joined.fps == src.fps
    for k, (s, e) in joined.episodes.items():
        s0, e0 = src.episodes[sorted(src.episodes)[k % n]]
        assert e - s == e0 - s0
        for key, col in joined.columns.items():
            if key != "episode_index":
                np.testing.assert_array_equal(col[s:e], src.columns[key][s0:e0], err_msg=key)
        assert (joined.columns["episode_index"][s:e] == k).all()
    assert len(joined.columns["episode_index"]) == 2 * len(src.columns["episode_index"])
    assert concat_frames([src]) is src


def test_sequence_windows_never_cross_an_episode_of_the_join(small_frames) -> None:
    src = small_frames
    n, rows = len(src.episodes), len(src.columns["action"])
    joined = concat_frames([src, src])
    one, two = (SequenceDataset(f, 64, stride=48) for f in (src, joined))
    assert len(two) == 2 * len(one)
    for i, (start, end) in enumerate(two.windows):
        item = two[i]
        ep = int(item["episode_index"][0])
        s, e = joined.episodes[ep]
        assert s <= start < end == e  # the window's frames end with their own episode
        assert (item["episode_index"] == ep).all()
        real = item["mask"]
        frames = item["frame_index"][real]
        assert torch.equal(frames, frames[0] + torch.arange(len(frames)))
        # the same frames as the window at the same place of the source episode
        offset = rows if ep >= n else 0
        source_ep = int(src.columns["episode_index"][start - offset])
        assert src.episodes[source_ep] == (s - offset, e - offset)
        torch.testing.assert_close(item["observation"][real],
                                   torch.from_numpy(src.columns[src.observation_feature]
                                                    [start - offset:start - offset + int(real.sum())]))


def test_concat_frames_rejects_mismatched_parts(small_frames) -> None:
    src = small_frames
    with pytest.raises(ValueError, match="fps"):
        concat_frames([src, dataclasses.replace(src, fps=10)])
    fewer = {k: v for k, v in src.columns.items() if k != "perturbed"}
    with pytest.raises(ValueError, match="same fps and features"):
        concat_frames([src, dataclasses.replace(src, columns=fewer)])
    with pytest.raises(ValueError, match="same fps and features"):
        concat_frames([src, dataclasses.replace(src, observation_feature="observation.images.raycast")])
    with pytest.raises(ValueError, match="parts"):
        concat_frames([])


def test_datasets_fingerprint_of_one_and_of_several_roots(tmp_path: Path) -> None:
    copy, other = tmp_path / "copy", tmp_path / "other"
    shutil.copytree(SMALL, copy)
    shutil.copytree(SMALL, other)
    info = other / "meta" / "info.json"
    info.write_text(json.dumps(json.loads(info.read_text())))  # same metadata, other bytes
    one = dataset_fingerprint(SMALL)
    assert datasets_fingerprint([SMALL]) == one
    assert dataset_fingerprint(copy)["fingerprint"] == one["fingerprint"]  # wherever it lives
    b = dataset_fingerprint(other)["fingerprint"]
    assert b != one["fingerprint"]
    ab, ba = datasets_fingerprint([SMALL, other]), datasets_fingerprint([other, SMALL])
    assert len({ab["fingerprint"], ba["fingerprint"], one["fingerprint"], b}) == 4
    assert [d["fingerprint"] for d in ab["datasets"]] == [one["fingerprint"], b]
    assert datasets_fingerprint([SMALL, copy])["fingerprint"] != one["fingerprint"]


# --- training from a saved policy, on joined datasets ---


@pytest.fixture(scope="module")
def init_run(learner: Path, tmp_path_factory) -> tuple[Path, str]:
    """One step at lr 1e-12 from ``learner`` on canyon_expert_small joined with itself."""
    out = tmp_path_factory.mktemp("init") / "run"
    cfg = parse_config([*TINY, "--steps=1", NO_LEARNING, f"--init_from={learner}",
                        f"--data.extra_roots=[{SMALL}]", f"--output_dir={out}"])
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        train(cfg)
    return out, err.getvalue()


def test_init_from_starts_from_the_saved_weights(init_run, learner: Path) -> None:
    out, _ = init_run
    start = weights(GuardianPolicy.from_pretrained(learner))
    trained = weights(GuardianPolicy.from_pretrained(out / "checkpoints" / "step_000001"))
    cfg = parse_config([str(out / "train_config.yaml")])
    assert cfg.init_from == str(learner)
    torch.manual_seed(cfg.seed)
    seeded = weights(GuardianPolicy(cfg.policy))  # what the run starts from without init_from
    assert max_weight_difference(seeded, start) > 1e-2
    assert max_weight_difference(trained, start) < 1e-9


def test_init_from_rejects_another_architecture(learner: Path, tmp_path: Path) -> None:
    cfg = parse_config([*TINY, "--steps=1", "--policy.hidden_size=12", f"--init_from={learner}",
                        f"--output_dir={tmp_path / 'run'}"])
    with pytest.raises(ValueError, match=r"init_from .* differ in \{'hidden_size': \(8, 12\)\}"):
        train(cfg)
    assert not (tmp_path / "run").exists()  # refused before the run folder was written


def test_extra_roots_join_the_episodes(init_run) -> None:
    out, log = init_run
    n = open_dataset(SMALL).meta.total_episodes
    fingerprint = json.loads((out / "dataset_fingerprint.json").read_text())
    assert [d["root"] for d in fingerprint["datasets"]] == [SMALL, SMALL]
    assert fingerprint["fingerprint"] == datasets_fingerprint([SMALL, SMALL])["fingerprint"]
    final = json.loads((out / "final_metrics.json").read_text())
    assert final["dataset_fingerprint"] == fingerprint["fingerprint"]
    line = next(ln for ln in log.splitlines() if ln.startswith("train:"))
    train_eps, val_eps = int(line.split()[1]), int(line.split("val: ")[1].split()[0])
    assert train_eps + val_eps == 2 * n


def test_run_folder_resolves_to_its_best_checkpoint(init_run) -> None:
    out, _ = init_run
    best = json.loads((out / "checkpoints" / "best.json").read_text())["path"]
    assert resolve_pretrained(out) == out / "checkpoints" / best
    assert resolve_pretrained(str(out)) == out / "checkpoints" / best
    loaded = GuardianPolicy.from_pretrained(out)
    saved = GuardianPolicy.from_pretrained(out / "checkpoints" / best)
    assert max_weight_difference(weights(loaded), weights(saved)) == 0.0
    assert loaded.config.to_dict() == saved.config.to_dict()

"""The future-state auxiliary loss (``TrainConfig.aux``): its targets against a loop over
frames, its effect on training, its head's checkpointing, and its config checks."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from safetensors.torch import load_file
from test_training import TINY

from guardian_policy.policies import GuardianPolicy
from guardian_policy.training.auxiliary import future_state_loss, future_state_targets, target_scale
from guardian_policy.training.loop import train
from guardian_policy.training.train import RecipeError, parse_config

AUX = ["--aux.weight=1.0", "--aux.state_indices=[1, 5]", "--aux.horizons_s=[0.1, 0.25]"]


@settings(max_examples=50, deadline=None)
@given(st.lists(st.integers(1, 9), min_size=1, max_size=4), st.lists(st.integers(1, 6), min_size=1, max_size=3),
       st.integers(0, 2 ** 31 - 1))
def test_targets_are_the_change_over_each_horizon_inside_each_episode(lengths, horizons, seed):
    rng = np.random.default_rng(seed)
    state = rng.normal(size=(sum(lengths), 4)).astype(np.float32)
    bounds = np.cumsum([0, *lengths])
    episodes = {e: (int(bounds[e]), int(bounds[e + 1])) for e in range(len(lengths))}
    indices = [3, 0]
    targets, valid = future_state_targets(state, episodes, indices, horizons)
    assert targets.shape == valid.shape == (len(state), len(indices) * len(horizons))
    for start, end in episodes.values():
        for t in range(start, end):
            for j, i in enumerate(indices):
                for k, h in enumerate(horizons):
                    c = j * len(horizons) + k
                    if t + h < end:
                        assert valid[t, c]
                        assert targets[t, c] == pytest.approx(float(state[t + h, i]) - float(state[t, i]), abs=1e-6)
                    else:
                        assert not valid[t, c] and targets[t, c] == 0


def test_scale_is_the_standard_deviation_of_the_valid_training_targets():
    targets = np.array([[1.0, 5.0], [3.0, 5.0], [100.0, 0.0], [7.0, 0.0]], np.float32)
    valid = np.array([[True, True], [True, True], [False, True], [True, False]])
    rows = np.array([0, 1, 2])  # row 3 is another split's
    np.testing.assert_allclose(target_scale(targets, valid, rows), [np.std([1.0, 3.0]), np.std([5.0, 5.0, 0.0])])
    assert target_scale(targets, valid, np.array([0]))[0] == 1.0  # one value has no spread


def test_loss_counts_only_valid_targets_of_frames_that_count():
    pred = torch.zeros(1, 3, 2)
    target = torch.tensor([[[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]])
    valid = torch.tensor([[[True, False], [True, True], [True, True]]])
    frames = torch.tensor([[True, True, False]])  # the third frame is in the burn-in
    assert float(future_state_loss(pred, target, valid, frames)) == pytest.approx((1 + 9 + 16) / 3)
    assert float(future_state_loss(pred, target, torch.zeros_like(valid), frames)) == 0.0


def _losses(run: Path, key: str) -> dict[int, float]:
    lines = [json.loads(ln) for ln in (run / "metrics.jsonl").read_text().splitlines() if ln]
    return {r["step"]: r[key] for r in lines if r["kind"] == "train"}


def test_the_head_trains_the_policy_resumes_exactly_and_stays_out_of_the_saved_policy(tmp_path: Path):
    common = [*TINY, "--steps=6", "--save_every=1", "--keep_last=10", "--eval.every=0", "--eval.val_batches=1"]
    plain, aux = tmp_path / "plain", tmp_path / "aux"
    train(parse_config([*common, f"--output_dir={plain}"]))
    train(parse_config([*common, *AUX, f"--output_dir={aux}"]))
    step = lambda run, k: run / "checkpoints" / f"step_{k:06d}"  # noqa: E731
    # the same first step's action loss (same init and batch), then the aux gradient moves
    # the shared weights
    a, b = _losses(plain, "loss"), _losses(aux, "loss")
    assert a[1] == pytest.approx(b[1], abs=1e-7) and a[6] != b[6]
    w_plain, w_aux = load_file(str(step(plain, 6) / "model.safetensors")), load_file(str(step(aux, 6) / "model.safetensors"))
    assert set(w_plain) == set(w_aux)  # no head in the saved policy
    assert any(not torch.equal(w_plain[k], w_aux[k]) for k in w_plain)
    GuardianPolicy.from_pretrained(str(step(aux, 6)))
    state = torch.load(step(aux, 6) / "training_state.pt", weights_only=True)
    assert set(state["modules"]) == {"aux_head"}
    # resuming from step 3 continues the head as well: the same curve and weights
    resumed = tmp_path / "resumed"
    shutil.copytree(aux, resumed)
    for k in (4, 5, 6):
        shutil.rmtree(step(resumed, k))
    (resumed / "checkpoints" / "last.json").write_text(json.dumps({"step": 3, "path": "step_000003"}))
    train(parse_config([*common, *AUX, f"--output_dir={resumed}", "--resume"]))
    got, want = _losses(resumed, "aux_loss"), _losses(aux, "aux_loss")
    assert sorted(got) == list(range(1, 7)) and max(abs(got[s] - want[s]) for s in want) <= 1e-6
    resumed_state = torch.load(step(resumed, 6) / "training_state.pt", weights_only=True)
    for k, v in state["modules"]["aux_head"].items():
        torch.testing.assert_close(resumed_state["modules"]["aux_head"][k], v, rtol=0, atol=1e-6)


def test_the_aux_loss_falls_over_a_short_run(tmp_path: Path):
    """The roll's change over 0.25 s (what the ray image's tilt shows from frame to frame) is
    learnt within 150 tiny steps; on the three flights of the sample data the height and
    lateral offset a second ahead are not (they need the real recording)."""
    run = tmp_path / "run"
    train(parse_config([*TINY, "--aux.weight=1.0", "--aux.state_indices=[2]", "--aux.horizons_s=[0.25]",
                        "--steps=150", "--optim.lr=0.01", "--eval.every=0", "--eval.val_batches=1",
                        f"--output_dir={run}"]))
    curve = _losses(run, "aux_loss")
    first, last = np.mean([curve[s] for s in range(1, 11)]), np.mean([curve[s] for s in range(141, 151)])
    assert last < 0.8 * first, (first, last)


def test_bad_aux_fields_are_named(tmp_path: Path):
    with pytest.raises(RecipeError, match=r"aux.state_indices must name at least one state entry"):
        parse_config([*TINY, "--aux.weight=0.5"])
    with pytest.raises(RecipeError, match=r"aux.horizons_s must be positive seconds"):
        parse_config([*TINY, "--aux.weight=0.5", "--aux.state_indices=[1]", "--aux.horizons_s=[0]"])
    with pytest.raises(ValueError, match=r"aux.state_indices must be entries of observation.state \(size 9"):
        train(parse_config([*TINY, "--aux.weight=0.5", "--aux.state_indices=[9]", "--steps=1",
                            f"--output_dir={tmp_path / 'run'}"]))


def test_extra_columns_are_cut_into_the_same_windows():
    from test_training import SMALL

    from guardian_policy.data.loading import SequenceDataset, load_frames

    frames = load_frames(SMALL)
    n = len(frames.columns["action"])
    rows = np.arange(n, dtype=np.float32)[:, None] * np.ones((1, 3), np.float32)
    ds = SequenceDataset(frames, 8, stride=8, extra={"row": rows})
    for i in (0, len(ds) // 2, len(ds) - 1):
        start, end = (int(v) for v in ds.windows[i])
        item = ds[i]
        expect = np.minimum(np.arange(start, start + 8), end - 1)  # padded with the last frame
        np.testing.assert_array_equal(item["row"][:, 0].numpy(), expect)
        assert item["row"].shape == (8, 3)
    with pytest.raises(ValueError, match=r"extra\['row'\] must be a new key with one row per frame"):
        SequenceDataset(frames, 8, extra={"row": rows[:-1]})
    with pytest.raises(ValueError, match=r"extra\['action'\] must be a new key"):
        SequenceDataset(frames, 8, extra={"action": rows})

"""Action heads: two-hot targets, mode-seeking decode, losses, config, persistence, training."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from test_training import SMALL, TINY, losses

from guardian_policy.data.loading import SequenceDataset
from guardian_policy.policies import GuardianConfig, GuardianPolicy
from guardian_policy.policies.action_heads import BinnedHead, TanhHead, masked_mse
from guardian_policy.training.loop import loss_mask, train
from guardian_policy.training.train import parse_config


def _head(bins: int = 21, window: int = 2, low=(-1.0, -1.0), high=(1.0, 1.0)) -> BinnedHead:
    return BinnedHead(4, list(low), list(high), bins, window)


@st.composite
def bounds_and_targets(draw):
    # bounds a float32 config holds exactly, so that clipping leaves in-bounds targets alone
    lo = draw(st.floats(-5, 4, width=32))
    hi = float(torch.tensor(lo + draw(st.floats(0.1, 5)), dtype=torch.float32))
    bins = draw(st.integers(3, 41))
    t = draw(st.lists(st.floats(lo, hi), min_size=1, max_size=6))
    return lo, hi, bins, t


@settings(max_examples=80, deadline=None)
@given(bounds_and_targets())
def test_two_hot_expectation_is_the_target(case):
    lo, hi, bins, t = case
    head = _head(bins, low=(lo,), high=(hi,)).double()
    target = torch.tensor(t, dtype=torch.float64).clamp(lo, hi).unsqueeze(-1)  # (N, 1): A = 1
    q = head.two_hot(target)  # (N, 1, K)
    assert q.shape == (len(t), 1, bins)
    assert (q >= 0).all()
    torch.testing.assert_close(q.sum(-1), torch.ones(len(t), 1, dtype=torch.float64))
    assert ((q > 0).sum(-1) <= 2).all()
    # at most two neighbouring bins carry mass
    nz = [torch.nonzero(row).flatten().tolist() for row in q[:, 0]]
    assert all(len(k) == 1 or k[1] == k[0] + 1 for k in nz)
    expectation = (q * head.centers).sum(-1)
    torch.testing.assert_close(expectation, target, rtol=0, atol=1e-12 * max(1.0, abs(lo), abs(hi)))


def test_two_hot_clips_targets_to_the_bounds():
    head = _head(5, low=(-1.0, 0.0), high=(1.0, 2.0))
    q = head.two_hot(torch.tensor([[-3.0, 9.0]]))
    torch.testing.assert_close(q[0, 0], torch.tensor([1.0, 0, 0, 0, 0]))
    torch.testing.assert_close(q[0, 1], torch.tensor([0, 0, 0, 0, 1.0]))


@pytest.mark.parametrize("window", [0, 1, 2, 5])
def test_decode_of_a_one_hot_is_its_center(window):
    bins = 7
    head = _head(bins, window, low=(-1.0, -2.0), high=(1.0, 3.0))
    centers = torch.stack([torch.linspace(-1, 1, bins), torch.linspace(-2, 3, bins)])
    torch.testing.assert_close(head.centers, centers)
    for k in range(bins):
        logits = torch.full((2, bins), -math.inf)
        logits[:, k] = 0.0
        assert torch.equal(head.decode(logits), centers[:, k])


@st.composite
def bimodal(draw):
    bins = draw(st.integers(5, 31))
    window = draw(st.integers(0, 3))
    strong, weak = draw(st.lists(st.integers(0, bins - 1), min_size=2, max_size=2, unique=True))
    p_weak = draw(st.floats(0.05, 0.45))
    p_strong = p_weak + draw(st.floats(0.02, 0.5))
    floor = draw(st.floats(0.0, 0.3))
    return bins, window, strong, weak, p_strong, p_weak, floor


@settings(max_examples=100, deadline=None)
@given(bimodal())
def test_bimodal_decodes_within_the_stronger_modes_window(case):
    bins, window, strong, weak, p_strong, p_weak, floor = case
    head = _head(bins, window, low=(-1.0,), high=(1.0,)).double()
    p = torch.full((bins,), floor / bins, dtype=torch.float64)
    p[strong] += p_strong
    p[weak] += p_weak
    action = head.decode(p.log().view(1, bins)).item()
    c = head.centers[0]
    lo, hi = c[max(0, strong - window)].item(), c[min(bins - 1, strong + window)].item()
    assert lo - 1e-12 <= action <= hi + 1e-12


def test_left_or_right_expert_decodes_to_a_side_not_the_middle():
    # the canyon expert's pillar dodges: 55 % full left, 45 % full right (tanh + MSE learns ~0.1)
    head = _head(21, 2, low=(-1.0,), high=(1.0,))
    p = torch.zeros(21)
    p[0], p[-1] = 0.55, 0.45
    assert head.decode(p.log().view(1, 21)).item() == -1.0


def test_binned_loss_is_the_hand_computed_cross_entropy():
    head = _head(3, low=(-1.0, -1.0), high=(1.0, 1.0))  # centers -1, 0, 1
    logits = torch.tensor([[[[0.0, 1.0, 2.0], [0.0, 0.0, 0.0]],
                            [[5.0, 5.0, 5.0], [9.0, 0.0, 0.0]]]])  # (B=1, T=2, A=2, K=3)
    target = torch.tensor([[[0.5, -1.0], [0.3, 0.3]]])
    mask = torch.tensor([[True, False]])  # the second frame must not count
    lse = math.log(1 + math.e + math.e**2)
    ce_dim0 = -(0.5 * (1.0 - lse) + 0.5 * (2.0 - lse))  # q = (0, .5, .5)
    ce_dim1 = math.log(3.0)  # q = (1, 0, 0) on uniform logits
    expected = (ce_dim0 + ce_dim1) / 2
    assert head.loss(logits, target, mask).item() == pytest.approx(expected, rel=1e-6)


def test_binned_loss_gradcheck():
    torch.manual_seed(0)
    head = _head(9, low=(-1.0, -2.0), high=(1.0, 0.5)).double()
    logits = torch.randn(2, 3, 2, 9, dtype=torch.float64, requires_grad=True)
    target = torch.empty(2, 3, 2, dtype=torch.float64).uniform_(-2.5, 1.5)  # some out of bounds
    mask = torch.tensor([[True, True, False], [True, False, False]])
    assert torch.autograd.gradcheck(lambda z: head.loss(z, target, mask), (logits,))


def test_tanh_head_loss_is_the_masked_mse_of_its_action():
    torch.manual_seed(0)
    head = TanhHead(4, [-1.0, 0.0], [1.0, 2.0])
    z = head(torch.randn(2, 3, 4))
    target, mask = torch.rand(2, 3, 2), torch.tensor([[True, True, False], [False, True, True]])
    assert torch.equal(head.loss(z, target, mask), masked_mse(head.decode(z), target, mask))


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"action_head": "gauss"}, "action_head must be one of"),
        ({"action_head": "binned", "action_bins": 2}, "action_bins must be >= 3"),
        ({"action_head": "binned", "bin_decode_window": -1}, "bin_decode_window must be >= 0"),
    ],
)
def test_bad_action_head_config_names_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GuardianConfig(**kwargs)


def test_binned_policy_save_then_load_gives_identical_actions(tmp_path: Path):
    config = GuardianConfig(action_head="binned", action_bins=11, bin_decode_window=1,
                            action_low=[-1.0, -0.5], action_high=[1.0, 0.5])
    torch.manual_seed(0)
    policy = GuardianPolicy(config)
    assert policy.action_head.weight.shape == (2 * 11, policy.core.output_size)
    obs = torch.rand(3, *config.image_shape)
    a = policy(TensorDict({"observation": obs}, [3]))["action"]
    policy.save_pretrained(tmp_path / "p")
    loaded = GuardianPolicy.from_pretrained(tmp_path / "p")
    assert loaded.config == config
    assert torch.equal(loaded(TensorDict({"observation": obs}, [3]))["action"], a)
    assert ((a >= torch.tensor([-1.0, -0.5])) & (a <= torch.tensor([1.0, 0.5]))).all()
    action, _, _, logits = policy.run(obs[:, None], return_head_output=True)
    assert logits.shape == (3, 1, 2, 11)
    assert torch.equal(action[:, 0], a)


def test_configs_without_the_field_load_as_tanh(tmp_path: Path):
    """Policies saved before the binned head existed (no ``action_head`` key) load as tanh."""
    import shutil

    shipped = Path(__file__).resolve().parents[1] / "guardian_policy" / "pretrained" / "canyon_cfc"
    old = tmp_path / "old"
    shutil.copytree(shipped, old)
    saved = json.loads((old / "config.json").read_text())
    for key in ("action_head", "action_bins", "bin_decode_window"):
        saved.pop(key, None)
    (old / "config.json").write_text(json.dumps(saved))
    policy = GuardianPolicy.from_pretrained(old)
    assert isinstance(policy.action_head, TanhHead) and policy.loss_name == "mse"
    obs = torch.rand(2, 1, 3, 19, 33)
    same = GuardianPolicy.from_pretrained(shipped)
    proprio = torch.rand(2, 1, 9)
    assert torch.equal(policy.run(obs, proprio=proprio)[0], same.run(obs, proprio=proprio)[0])


def test_tiny_binned_run_lowers_the_loss_and_writes_a_loadable_checkpoint(tmp_path: Path):
    out = tmp_path / "binned"
    cfg = parse_config([*TINY, "--policy.action_head=binned", "--policy.action_bins=11",
                        "--steps=30", "--batch_size=8", "--optim.lr=0.01", "--save_every=30",
                        "--eval.every=30", f"--output_dir={out}"])
    final = train(cfg, command="pytest tiny binned run")
    assert sorted(losses(out)) == list(range(1, 31))
    lines = [json.loads(ln) for ln in (out / "metrics.jsonl").read_text().splitlines() if ln]
    assert {r["loss_name"] for r in lines if r["kind"] == "train"} == {"cross_entropy"}
    assert math.isfinite(final["final_train_cross_entropy"]) and "final_train_mse" not in final
    assert math.isfinite(next(r for r in lines if r["kind"] == "eval")["val_mse"])

    ds = SequenceDataset(SMALL, cfg.data.seq_len)
    batch = torch.utils.data.default_collate([ds[i] for i in range(0, len(ds), 4)])
    torch.manual_seed(cfg.seed)
    before = GuardianPolicy(cfg.policy, write_saliency=False)
    after = GuardianPolicy.from_pretrained(out / "checkpoints" / "step_000030", write_saliency=False)
    assert after.config.action_head == "binned"
    mask = loss_mask(batch, cfg.data.burn_in)
    with torch.no_grad():
        l0, l1 = (p.action_loss(p.run(batch["observation"], None, batch["is_init"][..., 0],
                                      return_head_output=True)[3], batch["action"], mask).item()
                  for p in (before, after))
    assert l1 < 0.9 * l0, f"cross-entropy did not fall: {l0:.4f} before training, {l1:.4f} after"
    action = GuardianPolicy.from_pretrained(out).run(torch.rand(1, 3, 3, 19, 33))[0]
    assert action.shape == (1, 3, 2) and action.abs().max() <= 1.0

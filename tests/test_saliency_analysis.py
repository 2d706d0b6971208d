"""Saliency analysis: mass near the waypoint, entropy, SSIM, stability under noise."""

import importlib.util
import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from guardian_policy.attention.analysis import (
    mass_near,
    saliency_entropy,
    ssim,
    stability_under_noise,
)

H, W = 19, 33


def _ssim_loop(a, b, L=1.0, win=7, gaussian=False):
    """Reference SSIM of one pair, window by window (interior pixels only)."""
    pad = (win - 1) // 2
    if gaussian:
        k = np.exp(-0.5 * (np.arange(-pad, pad + 1) / 1.5) ** 2)
        wts = np.outer(k, k)
        wts /= wts.sum()
    C1, C2 = (0.01 * L) ** 2, (0.03 * L) ** 2
    vals = []
    for i in range(pad, a.shape[0] - pad):
        for j in range(pad, a.shape[1] - pad):
            x = a[i - pad:i + pad + 1, j - pad:j + pad + 1]
            y = b[i - pad:i + pad + 1, j - pad:j + pad + 1]
            if gaussian:
                mx, my = (wts * x).sum(), (wts * y).sum()
                vx = (wts * (x - mx) ** 2).sum()
                vy = (wts * (y - my) ** 2).sum()
                cxy = (wts * (x - mx) * (y - my)).sum()
            else:
                mx, my = x.mean(), y.mean()
                vx, vy = x.var(ddof=1), y.var(ddof=1)
                cxy = ((x - mx) * (y - my)).sum() / (x.size - 1)
            vals.append((2 * mx * my + C1) * (2 * cxy + C2)
                        / ((mx ** 2 + my ** 2 + C1) * (vx + vy + C2)))
    return float(np.mean(vals))


# ------------------------------------------------------------------------- mass_near


def test_mass_near_planted_maps():
    mask = np.zeros((4, H, W), bool)
    mask[:, 9, 16] = True
    sal = np.zeros((4, H, W))
    sal[0, 9, 16] = 3.0  # all at the mask
    sal[1, 0, 0] = 1.0  # all far
    sal[2, 9, 16], sal[2, 0, 0] = 1.0, 1.0  # half / half
    sal[3, 9, 18] = 1.0  # 2 px away
    got = mass_near(sal, mask, radius_px=1.5)
    np.testing.assert_allclose(got, [1.0, 0.0, 0.5, 0.0])
    assert mass_near(sal[3:], mask[3:], radius_px=2.0)[0] == 1.0  # the radius is inclusive
    # diagonal neighbour: sqrt(2) px
    sal5 = np.zeros((1, H, W))
    sal5[0, 10, 17] = 1.0
    assert mass_near(sal5, mask[:1], 1.0)[0] == 0.0
    assert mass_near(sal5, mask[:1], 1.42)[0] == 1.0


def test_mass_near_torch_and_nan():
    mask = torch.zeros(3, H, W, dtype=torch.bool)
    mask[0, 2:4, 2:4] = True
    mask[2, 5, 5] = True
    sal = torch.rand(3, H, W)
    sal[2] = 0.0
    got = mass_near(sal, mask, 0.0)
    assert got.dtype == np.float64 and got.shape == (3,)
    assert got[0] == pytest.approx(float(sal[0, 2:4, 2:4].sum() / sal[0].sum()))
    assert math.isnan(got[1]) and math.isnan(got[2])  # empty mask; no mass


def test_mass_near_bad_arguments():
    sal = np.ones((2, H, W))
    with pytest.raises(ValueError, match="mask"):
        mass_near(sal, np.ones((2, H, W + 1), bool), 1.0)
    with pytest.raises(ValueError, match="radius_px"):
        mass_near(sal, np.ones((2, H, W), bool), -1.0)
    with pytest.raises(ValueError, match="saliency"):
        mass_near(-sal, np.ones((2, H, W), bool), 1.0)
    with pytest.raises(TypeError, match="saliency"):
        mass_near([[1.0]], np.ones((1, 1), bool), 1.0)


# --------------------------------------------------------------------------- entropy


def test_entropy_uniform_one_hot_and_zero():
    sal = np.zeros((4, H, W))
    sal[0] = 0.3
    sal[1, 4, 7] = 5.0
    sal[2, :, :W // 2] = 1.0  # half the pixels
    got = saliency_entropy(sal)
    assert got[0] == pytest.approx(1.0) and got[1] == pytest.approx(0.0, abs=1e-12)
    assert got[2] == pytest.approx(math.log(H * (W // 2)) / math.log(H * W))
    assert math.isnan(got[3])
    assert saliency_entropy(torch.ones(H, W)).shape == (1,)


@given(arrays(np.float64, (2, 5, 6), elements=st.floats(0.0, 10.0)))
def test_entropy_in_unit_interval(sal):
    got = saliency_entropy(sal)
    ok = ~np.isnan(got)
    assert ((got[ok] >= 0) & (got[ok] <= 1)).all()
    np.testing.assert_array_equal(np.isnan(got), sal.reshape(2, -1).sum(1) == 0)


# ------------------------------------------------------------------------------ ssim


def test_ssim_identity_symmetry_and_noise():
    rng = np.random.default_rng(0)
    a = ndimage_smooth(rng.random((3, H, W)))
    np.testing.assert_allclose(ssim(a, a), 1.0)
    b = np.clip(a + 0.1 * rng.standard_normal(a.shape), 0, 1)
    np.testing.assert_allclose(ssim(a, b), ssim(b, a))
    prev = np.ones(3)
    for std in (0.02, 0.1, 0.3):
        noisy = np.clip(a + std * np.random.default_rng(1).standard_normal(a.shape), 0, 1)
        got = ssim(a, noisy)
        assert (got < prev).all()
        prev = got
    assert ssim(torch.from_numpy(a), torch.from_numpy(a)).shape == (3,)


def ndimage_smooth(x):
    from scipy import ndimage

    return ndimage.gaussian_filter(x, (0, 1.5, 1.5))


@pytest.mark.parametrize("gaussian", [False, True])
@pytest.mark.parametrize("win", [3, 5, 7])
def test_ssim_matches_loop_reference(gaussian, win):
    rng = np.random.default_rng(3)
    a, b = rng.random((2, 12, 14)), rng.random((2, 12, 14))
    b[1] = 0.7 * a[1] + 0.3 * b[1]
    got = ssim(a, b, data_range=1.0, win=win, gaussian=gaussian)
    ref = [_ssim_loop(a[i], b[i], 1.0, win, gaussian) for i in range(2)]
    np.testing.assert_allclose(got, ref, rtol=1e-10)
    got = ssim(3 * a, 3 * b, data_range=3.0, win=win, gaussian=gaussian)
    np.testing.assert_allclose(got, ref, rtol=1e-10)  # scale-invariant with its range


@pytest.mark.skipif(importlib.util.find_spec("skimage") is None, reason="skimage not installed")
def test_ssim_matches_skimage():
    from skimage.metrics import structural_similarity

    rng = np.random.default_rng(4)
    a = rng.random((2, 40, 48))
    b = np.clip(a + 0.2 * rng.standard_normal(a.shape), 0, 1)
    ref = [structural_similarity(a[i], b[i], data_range=1.0) for i in range(2)]
    np.testing.assert_allclose(ssim(a, b), ref, rtol=1e-7)
    ref = [structural_similarity(a[i], b[i], data_range=1.0, gaussian_weights=True, sigma=1.5,
                                 use_sample_covariance=False) for i in range(2)]
    np.testing.assert_allclose(ssim(a, b, win=11, gaussian=True), ref, rtol=1e-7)


def test_ssim_small_maps_and_bad_arguments():
    a = np.random.default_rng(0).random((1, 4, 6))
    assert ssim(a, a)[0] == pytest.approx(1.0)  # window shrunk to 3
    with pytest.raises(ValueError, match="same shape"):
        ssim(np.ones((1, 5, 5)), np.ones((1, 5, 6)))
    with pytest.raises(ValueError, match="data_range"):
        ssim(a, a, data_range=0.0)
    with pytest.raises(ValueError, match="win"):
        ssim(a, a, win=4)
    with pytest.raises(ValueError, match="3 x 3"):
        ssim(np.ones((1, 2, 5)), np.ones((1, 2, 5)))
    with pytest.raises(ValueError, match="a must be finite"):
        ssim(np.full((1, 5, 5), np.nan), np.ones((1, 5, 5)))


# ------------------------------------------------------------------------- stability


def test_stability_of_an_input_blind_policy_is_one():
    fixed = torch.rand(H, W)
    obs = torch.rand(5, 3, H, W)
    got = stability_under_noise(lambda x: fixed.expand(len(x), H, W), obs, 0.2, 3, seed=0)
    np.testing.assert_allclose(got, 1.0)
    assert got.shape == (5,)


def test_stability_decreases_with_noise_and_is_seeded():
    rng = np.random.default_rng(0)
    obs = ndimage_smooth(rng.random((4, 3, H, W)).reshape(12, H, W)).reshape(4, 3, H, W)

    def policy_fn(x):  # saliency = the depth channel itself
        return x[:, 0] ** 2

    low = stability_under_noise(policy_fn, obs, 0.02, 4, seed=1)
    high = stability_under_noise(policy_fn, obs, 0.2, 4, seed=1)
    assert (high < low).all() and (low <= 1.0 + 1e-12).all()
    np.testing.assert_array_equal(low, stability_under_noise(policy_fn, obs, 0.02, 4, seed=1))
    np.testing.assert_allclose(stability_under_noise(policy_fn, obs, 0.0, 2), 1.0)


@pytest.mark.parametrize("n_draws", [0, -1, 1.5])
def test_stability_bad_arguments(n_draws):
    obs = torch.rand(2, 3, H, W)
    with pytest.raises(ValueError, match="n_draws"):
        stability_under_noise(lambda x: x[:, 0], obs, 0.1, n_draws)
    with pytest.raises(ValueError, match="noise_std"):
        stability_under_noise(lambda x: x[:, 0], obs, -0.1, 2)
    with pytest.raises(ValueError, match="observations"):
        stability_under_noise(lambda x: x[:, 0], obs[0], 0.1, 2)
    with pytest.raises(TypeError, match="policy_fn"):
        stability_under_noise(None, obs, 0.1, 2)
    with pytest.raises(ValueError, match="one map per observation"):
        stability_under_noise(lambda x: x[:1, 0], obs, 0.1, 2)

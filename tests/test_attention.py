"""Weighted centers, distances and gaze maps against brute force and closed forms."""

from fractions import Fraction

import numpy as np
import pytest
import torch
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from guardian_policy.attention import attention_center, attention_distance, gaze_to_map


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 3), st.integers(1, 9), st.integers(1, 9)),
              elements=st.floats(0, 10)))
@example(np.array([[[5e-324, 5e-324]]]))  # subnormal weights
@example(np.array([[[1e308, 1e308], [1e308, 0.0]]]))  # sums that would overflow
def test_center_equals_brute_force(maps):
    """Against exact rational arithmetic on the same float weights (subnormals included)."""
    ours, valid = attention_center(torch.from_numpy(maps), return_valid=True)
    for b in range(maps.shape[0]):
        h, w = maps.shape[1:]
        weights = [[Fraction(float(maps[b, i, j])) for j in range(w)] for i in range(h)]
        mass = sum(sum(row) for row in weights)
        if mass == 0:
            assert not valid[b] and torch.isnan(ours[b]).all()
            continue
        cx = float(sum(weights[i][j] * Fraction(2 * j + 1, 2 * w) for i in range(h) for j in range(w)) / mass)
        cy = float(sum(weights[i][j] * Fraction(2 * i + 1, 2 * h) for i in range(h) for j in range(w)) / mass)
        assert valid[b]
        np.testing.assert_allclose(ours[b].numpy(), [cx, cy], rtol=1e-9, atol=1e-12)
        assert 0 < ours[b, 0] < 1 and 0 < ours[b, 1] < 1


def test_single_pixel_center_origin_top_left():
    m = torch.zeros(4, 8)
    m[0, 7] = 1.0  # top-right pixel
    np.testing.assert_allclose(attention_center(m).numpy(), [7.5 / 8, 0.5 / 4])


@settings(max_examples=40, deadline=None)
@given(st.floats(0.25, 0.75), st.floats(0.25, 0.75), st.floats(0.25, 0.75), st.floats(0.25, 0.75))
def test_gaze_map_center_recovers_gaze_and_distance(x1, y1, x2, y2):
    pts = torch.tensor([[x1, y1], [x2, y2]], dtype=torch.float64)
    maps = gaze_to_map(pts, None, (60, 80), sigma=0.04)
    centers = attention_center(maps)
    np.testing.assert_allclose(centers.numpy(), pts.numpy(), atol=2e-3)
    d = attention_distance(centers[0], centers[1])
    assert float(d) == pytest.approx(float(np.hypot(x1 - x2, y1 - y2)), abs=3e-3)


def test_invalid_gaze_gives_empty_map():
    pts = torch.tensor([[0.55, 0.45], [float("nan"), 0.2], [1.5, 0.5], [0.3, 0.3]])
    valid = torch.tensor([True, True, True, False])
    maps = gaze_to_map(pts, valid, (10, 10))
    assert maps[0].max() == pytest.approx(1.0, abs=0.05)
    assert torch.count_nonzero(maps[1:]) == 0


def test_bad_inputs_name_the_argument():
    with pytest.raises(ValueError, match="maps must be non-negative"):
        attention_center(-torch.ones(1, 3, 3))
    with pytest.raises(ValueError, match="maps must have 2 or 3 dimensions"):
        attention_center(torch.ones(3))
    with pytest.raises(ValueError, match="maps must be finite"):
        attention_center(torch.full((1, 2, 2), float("nan")))
    with pytest.raises(ValueError, match="sigma"):
        gaze_to_map(torch.zeros(1, 2), None, (4, 4), sigma=0.0)
    with pytest.raises(ValueError, match=r"points must have shape"):
        gaze_to_map(torch.zeros(1, 3), None, (4, 4))


def test_center_of_a_map_with_gradient_is_differentiable():
    """A soft switch trains through the centers: d center_x / d w_j = (x_j - center_x) / mass,
    here for one row."""
    w = torch.tensor([[[1.0, 2.0, 1.0, 4.0]]], dtype=torch.float64, requires_grad=True)
    c = attention_center(w)
    c[0, 0].backward()
    xs = (torch.arange(4, dtype=torch.float64) + 0.5) / 4
    expect = (xs - c[0, 0].detach()) / w.detach().sum()
    torch.testing.assert_close(w.grad[0, 0], expect, rtol=1e-12, atol=1e-15)

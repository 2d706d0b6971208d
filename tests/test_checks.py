"""``guardian_policy.utils.checks``'s finiteness and range helpers answer as torch's own
reductions do, for every shape, dtype and device form they are given (the numpy pass on CPU
is only a cheaper route to the same answer)."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from guardian_policy.utils.checks import all_finite, check_finite, finite_rows, value_range

SPECIALS = (float("nan"), float("inf"), float("-inf"))


@st.composite
def tensors(draw):
    shape = tuple(draw(st.lists(st.integers(0, 4), min_size=1, max_size=4)))
    dtype = draw(st.sampled_from([torch.float16, torch.float32, torch.float64, torch.bfloat16, torch.int64]))
    seed = draw(st.integers(0, 2**31 - 1))
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(shape, generator=gen, dtype=torch.float64)
    n_bad = draw(st.integers(0, 3))
    flat = x.view(-1)
    for _ in range(n_bad if flat.numel() else 0):
        flat[draw(st.integers(0, flat.numel() - 1))] = draw(st.sampled_from(SPECIALS))
    if not dtype.is_floating_point:
        x = torch.nan_to_num(x, nan=0.0, posinf=1.0, neginf=-1.0)
    x = x.to(dtype)
    if draw(st.booleans()) and dtype.is_floating_point:
        x.requires_grad_(True)
    if draw(st.booleans()) and x.ndim >= 2:
        x = x.transpose(0, -1)  # a non-contiguous view
    return x


@settings(max_examples=200, deadline=None)
@given(x=tensors(), data=st.data())
def test_finite_rows_and_all_finite_agree_with_torch(x, data):
    batch_dims = data.draw(st.integers(0, x.ndim))
    want = torch.isfinite(x)
    if batch_dims < x.ndim:
        want = want.flatten(batch_dims).all(-1)
    got = finite_rows(x, batch_dims)
    assert got.dtype == torch.bool and got.shape == want.shape == x.shape[:batch_dims]
    assert torch.equal(got, want)
    assert all_finite(x) == bool(torch.isfinite(x).all())


def test_value_range_and_check_finite():
    x = torch.tensor([[0.25, -3.0], [7.5, 1.0]], dtype=torch.float32)
    assert value_range(x) == (-3.0, 7.5) == value_range(x.to(torch.bfloat16))
    assert all(np.isnan(v) for v in value_range(torch.tensor([1.0, float("nan")])))
    with pytest.raises(ValueError, match=r"obs must be finite\. Got 1 NaN or inf"):
        check_finite("obs", torch.tensor([1.0, float("inf")], requires_grad=True))
    ints = torch.tensor([1, 2])
    assert check_finite("n", ints) is ints  # integer tensors are finite by construction

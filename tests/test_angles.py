"""``wrap_angle``: into [-pi, pi), by whole turns, the same for floats and arrays."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from guardian_policy.utils.angles import wrap_angle


@settings(max_examples=300, deadline=None)
@given(a=st.floats(-1e4, 1e4))
def test_wraps_by_whole_turns_into_minus_pi_to_pi(a):
    w = wrap_angle(a)
    assert -math.pi <= w < math.pi
    turns = (a - w) / (2 * math.pi)
    assert abs(turns - round(turns)) < 1e-9
    assert wrap_angle(np.array([a, a]))[0] == w  # an array wraps as a float does


def test_the_boundaries_and_nan():
    assert wrap_angle(math.pi) == -math.pi and wrap_angle(-math.pi) == -math.pi
    assert wrap_angle(0.0) == 0.0 and wrap_angle(3 * math.pi / 2) == -math.pi / 2
    assert math.isnan(wrap_angle(math.nan))

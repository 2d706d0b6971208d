"""Angles: the one wrap to ``[-pi, pi)`` every layer uses."""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """``a`` (rad) wrapped to ``[-pi, pi)``: ``(a + pi) mod 2 pi - pi``, the modulo taking
    the divisor's sign, as Python's ``%`` and numpy's ``remainder`` both do (so a float and
    an array of floats wrap to the same values). Any shape; NaN stays NaN."""
    return (a + math.pi) % (2 * math.pi) - math.pi

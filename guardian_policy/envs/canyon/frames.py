"""Rotations between the aircraft body frame (x forward, y right, z down) and the world.

The world frame is east-north-up (see :mod:`guardian_policy.envs.canyon.world`).
"""

from __future__ import annotations

import math

import numpy as np


def body_to_world(roll: float, pitch: float, heading: float) -> np.ndarray:
    """Rotation ``(3, 3)`` taking body-frame (FRD) vectors to world ENU vectors (rad in)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    ch, sh = math.cos(heading), math.sin(heading)
    # NED <- body is Rz(heading) Ry(pitch) Rx(roll); ENU swaps the N and E rows and
    # flips the down row.
    return np.array([
        [cp * sh, sr * sp * sh + cr * ch, cr * sp * sh - sr * ch],
        [cp * ch, sr * sp * ch - cr * sh, cr * sp * ch + sr * sh],
        [sp, -(sr * cp), -(cr * cp)],
    ])

"""CanyonRun's privileged state: what an asymmetric critic may read and the guardian may not.

The guardian sees a 19 x 33 ray image and six instruments. A value network trained beside it
(:mod:`guardian_policy.training.finetune`) may read the env's ground truth from ``info``, so
that its estimate of the return does not suffer the guardian's partial view of the canyon
(asymmetric actor-critic, Pinto et al. 2018). Every entry is scaled to order one:

=========  ==================================================================  ==========
entries    what (canyon frame: along-track ``s``, lateral ``e``, height ``h``)  scale
=========  ==================================================================  ==========
0 .. 5     lateral offset / half-width, heading error (rad), height / depth,      1
           roll, pitch (rad), airspeed / 110 m/s
6 .. 9     next obstacle kind, one-hot (none, pillar, beam, wall with a gap)      1
10         along-track distance to the next obstacle's front face, capped        / 800 m
11 .. 34   its 4 boxes: (s_min - s, s_max - s) / 800 m, (e_min - e, e_max - e,   clipped to
           h_min - h, h_max - h) / 50 m; zeros for unused rows                   [-4, 4]
35 .. 38   next waypoint: (s, e, h) relative / (500, 50, 50) m, and whether one   clipped
           is left                                                               to [-4, 4]
39 .. 48   the centerline 50 .. 500 m ahead: its lateral offset from the           / 100 m
           aircraft's heading line
49 .. 58   the half-width there at half depth                                    / 100 m
=========  ==================================================================  ==========
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from guardian_policy.envs.canyon.canyon_run import CENTERLINE_AHEAD
from guardian_policy.envs.canyon.world import MAX_BOXES_PER_OBSTACLE
from guardian_policy.utils.angles import wrap_angle

PRIVILEGED_SIZE = 11 + 6 * MAX_BOXES_PER_OBSTACLE + 4 + 2 * CENTERLINE_AHEAD
"""Entries of :func:`privileged_state` (59)."""
_RANGE = 800.0  # the ray image's range (m): farther obstacles are out of sight anyway
_NEAR = 50.0  # lateral and vertical scale (m): a canyon's half-width is 40-90 m
_CRUISE = 110.0  # the F-16's cruise speed (m/s)
_CLIP = 4.0


def privileged_state(info: Mapping[str, Any]) -> np.ndarray:
    """The table's entries from one step's ``info``, float32 ``(PRIVILEGED_SIZE,)``, finite.

    Args:
        info: a CanyonRun ``reset`` / ``step`` info (see ``CanyonRunEnv``'s Info table).
    """
    s, e, h = (float(x) for x in info["canyon_frame"])
    half, depth = max(float(info["half_width"]), 1.0), max(float(info["canyon_depth"]), 1.0)
    roll, pitch, heading = (float(x) for x in info["attitude"])
    head_err = wrap_angle(heading - float(info["canyon_heading"]))
    out = np.zeros(PRIVILEGED_SIZE, np.float64)
    out[:6] = (e / half, head_err, h / depth, roll, pitch, float(info["airspeed"]) / _CRUISE)
    kind = int(info["obstacle_kind"])
    out[6 + min(max(kind, 0), 3)] = 1.0
    out[10] = min(float(info["obstacle_distance"]), _RANGE) / _RANGE
    boxes = np.asarray(info["obstacle_boxes"], np.float64)[: int(info["obstacle_num_boxes"])]
    rel = np.zeros((MAX_BOXES_PER_OBSTACLE, 6))
    if len(boxes):
        rel[: len(boxes)] = np.column_stack([(boxes[:, :2] - s) / _RANGE, (boxes[:, 2:4] - e) / _NEAR,
                                             (boxes[:, 4:6] - h) / _NEAR])
    out[11:11 + rel.size] = rel.ravel()
    i = 11 + rel.size
    if bool(info["has_next_waypoint"]):
        ws, we, wh = (float(x) for x in info["next_waypoint_canyon"])
        out[i:i + 4] = ((ws - s) / 500.0, (we - e) / _NEAR, (wh - h) / _NEAR, 1.0)
    i += 4
    # the centerline points in the aircraft's horizontal frame: lateral offset from its heading
    pos = np.asarray(info["position"], np.float64)
    ahead = np.asarray(info["centerline_ahead"], np.float64)[:, :2] - pos[:2]
    right = np.array([math.cos(heading), -math.sin(heading)])  # heading is clockwise from north
    out[i:i + CENTERLINE_AHEAD] = ahead @ right / 100.0
    out[i + CENTERLINE_AHEAD:] = np.asarray(info["half_width_ahead"], np.float64)[:, 2] / 100.0
    return np.nan_to_num(np.clip(out, -_CLIP, _CLIP), nan=0.0, posinf=_CLIP, neginf=-_CLIP).astype(np.float32)

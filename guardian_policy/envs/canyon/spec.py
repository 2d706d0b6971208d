"""CanyonRun's record for the package (:class:`~guardian_policy.envs.spec.EnvSpec`).

The reserved seeds are rows of the seeds table of :mod:`guardian_policy.training.config`
(a test checks that they agree).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from guardian_policy.envs.spec import EnvSpec

CANYON_RUN_ID = "guardian_policy/CanyonRun-v0"
IMAGE_KEY = "raycast"
"""The observation entry of CanyonRun's ray image."""


def canyon_record_fields(info: Mapping[str, Any]) -> dict[str, Any]:
    """CanyonRun's fields of an episode record, from the last step's info: ``distance``
    flown (m), waypoints ``caught`` and their ``total``."""
    return {
        "distance": float(info.get("distance", 0.0)),
        "caught": int(info.get("waypoints_caught", 0)),
        "total": int(info.get("waypoints_total", 0)),
    }


CANYON_SPEC = EnvSpec(
    env_id=CANYON_RUN_ID, name="CanyonRun", image_key=IMAGE_KEY, action_names=("roll", "pitch"),
    expert="guardian_policy.envs.canyon.expert:CanyonExpert",
    gaze_targets=("waypoint", "threat", "path"), default_control_rate=20.0,
    record_fields=canyon_record_fields, paper="simulation", ttc="raycast",
    qp_model="guardian_policy.coop.linear_models:fixed_wing_model",
    task="Fly down the canyon, catch the waypoints, avoid walls and obstacles.",
    attention_analysis=True, video_image="raycast", video_scale=16,
    privileged_state="guardian_policy.envs.canyon.privileged:privileged_state",
    reserved_seeds=((1000, 1087, "expert demonstration"), (1200, 1999, "DAgger"),
                    (2000, 2049, "pilot demonstration"), (5000, 5099, "validation"),
                    (10_000, 19_999, "expert tuning"), (20_000, 20_999, "model identification"),
                    (100_000, 199_999, "fine-tuning")),
)

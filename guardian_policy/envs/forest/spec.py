"""ForestTarget's record for the package (:class:`~guardian_policy.envs.spec.EnvSpec`).

Its ``reset_options`` is the evaluation schedule of start points and seasons
(:func:`guardian_policy.envs.forest.world.evaluation_schedule`), a function of the seed
alone, so a seed flies the same start and season in every condition and profile.
"""

from __future__ import annotations

from guardian_policy.envs.spec import EnvSpec

FOREST_TARGET_ID = "guardian_policy/ForestTarget-v0"

FOREST_SPEC = EnvSpec(
    env_id=FOREST_TARGET_ID, name="ForestTarget", image_key="image",
    action_names=("vx", "vy", "vz", "yaw_rate"),
    expert="guardian_policy.envs.forest.expert:ForestExpert",
    human_intent="guardian_policy.envs.forest.teleoperator:ForestTeleoperator",
    gaze_targets=("waypoint", "threat", "path"), default_control_rate=10.0,
    figures=("max_deviation", "max_speed", "success_rate"), paper="field",
    reset_options="guardian_policy.envs.forest.world:evaluation_schedule", ttc="obstacles",
    qp_model="guardian_policy.coop.linear_models:quadrotor_velocity_model",
    task="Fly the quadrotor through the forest to the red chair; avoid trees and the ground.",
    video_image="rgb", video_scale=2,
    reserved_seeds=((3000, 3191, "expert demonstration"), (3200, 3247, "pilot demonstration"),
                    (4000, 4999, "DAgger"), (5100, 5199, "validation"),
                    (10_000, 29_999, "expert tuning"), (30_000, 30_099, "model identification")),
)

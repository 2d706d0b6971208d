# One simulated pilot profile's flights in ForestTarget: the training data of the forest's
# pilot-imitation network f_R (`forest_pilot_intermediate`, recipes/pilot_imitation_forest.yaml),
# whose VBP map stands in for the pilot's gaze when no eye tracker is used.
#
#   guardian-policy record recipes/record_forest_pilot.yaml
#
# Same env, start points and seasons schedule as recipes/record_forest_expert.yaml; no
# perturbations (f_R imitates the pilot as it flies).
env:
  id: guardian_policy/ForestTarget-v0
  kwargs:
    resolution: [72, 128]
    control_rate: 10.0
  image_key: image
  state_key: state
  # ForestTargetEnv's STATE_KEYS (units in its docstring: /10 m for the chair offsets and
  # distance, m, m/s, rad, rad/s)
  state_names: [target_forward, target_right, height, v_forward, v_right, v_up,
                roll, pitch, yaw_to_target, yaw_rate, distance]
  action_names: [vx, vy, vz, yaw_rate]   # heading-frame velocity commands and yaw rate, [-1, 1]
  reset_options:
    - {start: 0, season: spring}
    - {start: 1, season: autumn}
    - {start: 2, season: winter}
    - {start: 3, season: spring}
    - {start: 0, season: autumn}
    - {start: 1, season: winter}
    - {start: 2, season: spring}
    - {start: 3, season: autumn}
    - {start: 0, season: winter}
    - {start: 1, season: spring}
    - {start: 2, season: autumn}
    - {start: 3, season: winter}
  fps: 10
pilot:
  name: profile
  profile: intermediate
dataset:
  root: data_local/forest_pilot_intermediate_72
  repo_id: local/forest_pilot_intermediate_72
  task: "Fly the quadrotor through the forest to the red chair; avoid trees and the ground."
  robot_type: hummingbird
  float_copy: false
  video: true
  vcodec: libsvtav1
augment:
  enabled: false
episodes: 48
seed: 3200                # seeds 3200..3247: disjoint from the expert's demonstrations (3000..3191), validation (5100..) and test (0..99) seeds
workers: 1

# The guardian's ForestTarget training data: 192 flights of the privileged expert
# (guardian_policy.envs.forest.expert.ForestExpert) to the red chair, the paper's second
# experiment in simulation, with closed-loop recovery augmentation. 72x128 RGB stored as
# video (AV1, decoded with PyAV), ~173 frames per flight at 10 Hz.
#
#   guardian-policy record recipes/record_forest_expert.yaml --workers=2
#
# Episode i is reset with seed `seed + i` (forest, perturbations) and reset_options entry
# i % 12: every start point (0-3) meets every season (spring, autumn, winter) once in
# each block of 12 episodes, so the 192 flights are 16 per (start, season) pair, each in its
# own forest. meta/guardian_episodes.jsonl lists seed and options per episode.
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
  name: expert
dataset:
  root: data_local/forest_expert_72
  repo_id: local/forest_expert_72
  task: "Fly the quadrotor through the forest to the red chair; avoid trees and the ground."
  robot_type: hummingbird
  float_copy: false       # a float32 copy of 72x128 RGB is 111 kB/frame
  video: true
  vcodec: libsvtav1       # at 72x128 30.9 dB PSNR worst frame, 34.4 dB mean (tests/test_data_forest.py)
augment:
  # The paper's synthetic recovery sequences: about every 5 s of flight (10 Hz) the commands
  # are replaced for 0.3-0.8 s by a held random deflection, up to +-1.5 m/s forward,
  # +-0.9 m/s lateral, +-0.375 m/s vertical (at most 0.3 m of height: the ground is 1.8 m
  # below) and +-30 deg/s yaw, while the expert's corrective command stays the label.
  # ~9% of the frames; on seeds 3000-3009 the expert still reached the chair 10/10 times.
  enabled: true
  mode: action
  start_probability: 0.02
  warmup_steps: 10
  min_steps: 3
  max_steps: 8
  axis_magnitude: [0.5, 0.6, 0.25, 0.5]
episodes: 192
seed: 3000                # seeds 3000..3191: disjoint from the expert's tuning (>= 10000) and evaluation (0..19) seeds
workers: 1

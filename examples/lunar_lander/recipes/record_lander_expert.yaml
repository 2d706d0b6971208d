# The Lunar Lander guardian's training data: the pad-aware expert (lander_expert.PadExpert,
# the EnvSpec's expert) flying LunarLanderPad alone, 3x64x96 image + gymnasium's 8-vector
# state at 50 Hz, with closed-loop recovery augmentation.
#
#   export GUARDIAN_POLICY_ENV_MODULES=lunar_lander_pad PYTHONPATH=examples/lunar_lander
#   guardian-policy record examples/lunar_lander/recipes/record_lander_expert.yaml
#
# Seeds 20000..20079: the EnvSpec's reserved "expert demonstration" range (20000..20999),
# disjoint from the expert's tuning (10000..10999), the validation (21000..21199) and the
# evaluation seeds (0..299). The images are stored as 8-bit PNG frames only (the raster's
# flat colours lose nothing at 1/255; a float32 copy would be 74 kB a frame).
env:
  id: lunar_lander_pad:lunar_lander_example/LunarLanderPad-v0
  image_key: image
  state_key: state
  state_names: [x, y, vx, vy, angle, angular_velocity, left_leg, right_leg]   # STATE_KEYS
  action_names: [main, lateral]
  fps: 50
pilot:
  name: expert
dataset:
  root: data_local/lander_expert
  repo_id: local/lander_expert
  task: "Land the lander on the pad between the flags."
  robot_type: lunar_lander
  float_copy: false
  video: false
augment:
  # Recovery sequences: about every 2 s of flight (50 Hz) the actions are replaced for
  # 0.1-0.3 s by a held random deflection of up to 0.5 on each axis, while the expert's
  # corrective action stays the label.
  enabled: true
  mode: action
  start_probability: 0.01
  warmup_steps: 25
  min_steps: 5
  max_steps: 15
  magnitude: 0.5
episodes: 80
seed: 20000
workers: 1

# One simulated pilot profile's landings in LunarLanderPad: the training data of the
# pilot-imitation network f_R (its VisualBackProp map stands in for the pilot's gaze in
# attention_gated_saliency).
#
#   export GUARDIAN_POLICY_ENV_MODULES=lunar_lander_pad PYTHONPATH=examples/lunar_lander
#   guardian-policy record examples/lunar_lander/recipes/record_lander_pilot.yaml
#
# Seeds 23000..23049: the EnvSpec's "pilot demonstration" range. The profile is the canyon
# f_R's (`intermediate`, guardian_policy/pilots/profiles.yaml), flying the lander's expert
# through its perception delay, lapses and gaze; no perturbations: f_R imitates the pilot as
# it flies.
env:
  id: lunar_lander_pad:lunar_lander_example/LunarLanderPad-v0
  image_key: image
  state_key: state
  state_names: [x, y, vx, vy, angle, angular_velocity, left_leg, right_leg]
  action_names: [main, lateral]
  fps: 50
pilot:
  name: profile
  profile: intermediate
dataset:
  root: data_local/lander_pilot_intermediate
  repo_id: local/lander_pilot_intermediate
  task: "Land the lander on the pad between the flags."
  robot_type: lunar_lander
  float_copy: false
  video: false
augment:
  enabled: false
episodes: 50
seed: 23000
workers: 1

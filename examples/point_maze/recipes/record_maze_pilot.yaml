# One simulated pilot profile's episodes in PointMazeCamera: the training data of the
# pilot-imitation network f_R (its VisualBackProp map stands in for the pilot's gaze in
# attention_gated_saliency).
#
#   export GUARDIAN_POLICY_ENV_MODULES=point_maze_camera PYTHONPATH=examples/point_maze
#   guardian-policy record examples/point_maze/recipes/record_maze_pilot.yaml
#
# Seeds 23000..23199: the EnvSpec's "pilot demonstration" range. The profile is the one the
# canyon's and the lander's f_R imitate (`veteran` here: guardian_policy/pilots/profiles.yaml;
# the README says why), flying the maze's expert through its perception delay, lapses and
# gaze; no perturbations: f_R imitates the pilot as it flies.
env:
  id: point_maze_camera:point_maze_example/PointMazeCamera-v0
  image_key: image
  state_key: state
  state_names: [x, y, vx, vy]
  action_names: [force_x, force_y]
  fps: 20
pilot:
  name: profile
  profile: veteran
dataset:
  root: data_local/maze_pilot_veteran
  repo_id: local/maze_pilot_veteran
  task: "Roll the ball to the red goal without touching a wall."
  robot_type: point_maze
  float_copy: false
  video: false
augment:
  enabled: false
episodes: 200
seed: 23000
workers: 2

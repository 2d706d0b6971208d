# The maze guardian's training data: the planning expert (maze_expert.MazeExpert, the
# EnvSpec's expert) alone on PointMazeCamera, 3x64x64 image + the ball's 4-vector state at
# 20 Hz, with closed-loop recovery augmentation.
#
#   export GUARDIAN_POLICY_ENV_MODULES=point_maze_camera PYTHONPATH=examples/point_maze
#   guardian-policy record examples/point_maze/recipes/record_maze_expert.yaml
#
# Seeds 20000..20399: the EnvSpec's reserved "expert demonstration" range (20000..20999),
# disjoint from the expert's tuning (10000..10999), the validation (21000..21199) and the
# evaluation seeds (0..). Images are stored as 8-bit PNG frames only (MuJoCo renders 8-bit
# colour: a float32 copy would add nothing).
env:
  id: point_maze_camera:point_maze_example/PointMazeCamera-v0
  image_key: image
  state_key: state
  state_names: [x, y, vx, vy]   # STATE_KEYS
  action_names: [force_x, force_y]
  fps: 20
pilot:
  name: expert
dataset:
  root: data_local/maze_expert
  repo_id: local/maze_expert
  task: "Roll the ball to the red goal without touching a wall."
  robot_type: point_maze
  float_copy: false
  video: false
augment:
  # Recovery sequences: about once a second of flight (20 Hz) the action is replaced for
  # 0.05-0.15 s by a held random force of up to 0.3 on each axis (up to 1 m/s off the
  # expert's velocity), while the expert's corrective action stays the label.
  enabled: true
  mode: action
  start_probability: 0.05
  warmup_steps: 5
  min_steps: 1
  max_steps: 3
  magnitude: 0.3
episodes: 400
seed: 20000
workers: 2

# The maze guardian f_G (`guardian_maze_cfc`): behaviour cloning on the planning expert's
# episodes, then DAgger rounds (guardian_policy/training/dagger.py) in which the guardian
# flies whole episodes and the expert labels every frame.
#
#   export GUARDIAN_POLICY_ENV_MODULES=point_maze_camera PYTHONPATH=examples/point_maze
#   guardian-policy record examples/point_maze/recipes/record_maze_expert.yaml
#   guardian-policy dagger examples/point_maze/recipes/dagger_maze.yaml
#   python -m guardian_policy.training.export runs/guardian_maze_cfc_dagger guardian_maze_cfc \
#       --destination examples/point_maze
#
# Round 0 trains runs/guardian_maze_{head} on the expert's 400 episodes (seeds 20000..20399).
# Round k records data_local/maze_dagger_k (the env's DAgger seeds 22000 + 200 (k - 1) ..,
# 200 episodes: the round k - 1 guardian rolls from the first step to the end, the expert's
# action is stored as the label of every frame) and trains runs/guardian_maze_{head}_dagger
# (k = 1) / _daggerk from round k - 1 on the expert's episodes plus recordings 1..k. Each
# round's checkpoint is the one that reaches the goal most often on the validation seeds
# 21000..21039 (ties: the lower validation loss). --rounds=N runs N rounds; a killed run
# resumes.
name: guardian_maze_{head}
output_root: runs
recordings: data_local/maze_dagger
rounds: 2
first_seed: 22000          # the EnvSpec's DAgger seeds 22000..22999
seeds_per_round: 200
round_overrides:          # the DAgger rounds' budget, from round k - 1's weights
  1: [--train.steps=800]
  2: [--train.steps=800]
train:
  policy:
    # Neither preset fits 64x64 ("canyon" leaves 27x27x32 = 23k features, "drone" none).
    # Two stride-2 layers then two of stride 1 leave 10x10x16 = 1,600 features, one column
    # per 0.8 m of the 8 m view: the goal's cell (1 m) stays resolved. VisualBackProp runs
    # over the four.
    preset: null
    conv_layers: [[16, 5, 2], [32, 3, 2], [32, 3, 1], [16, 3, 1]]
    dense_units: 64
    image_shape: [3, 64, 64]
    head: cfc
    hidden_size: 32
    cfc_mode: default
    cfc_backbone_units: 64
    cfc_backbone_layers: 1
    fps: 20.0
    # the ball's position and velocity (STATE_KEYS); where the goal is, the guardian must
    # see in the image
    state_indices: [0, 1, 2, 3]
    action_dim: 2
    action_low: [-1.0, -1.0]
    action_high: [1.0, 1.0]
  data:
    root: data_local/maze_expert
    image_name: image
    seq_len: 16   # 0.8 s: the state holds the velocity, an episode lasts 2-5 s
    stride: 8
    burn_in: 4
    val_fraction: 0.1
    split_seed: 0
    num_workers: 0
  augment:
    noise_std: 0.01
  optim:
    lr: 0.001
    weight_decay: 0.0001
    warmup_steps: 50
    min_lr_ratio: 0.05
    grad_clip: 1.0
  eval:
    every: 250
    episodes: 40
    first_seed: 21000
    env_id: point_maze_camera:point_maze_example/PointMazeCamera-v0
    env_kwargs: {}
    observation_key: image
    metric: success_rate
    val_batches: 10
  steps: 2000
  batch_size: 32
  seed: 0
  log_every: 20
  save_every: 250
  keep_last: 20
  num_threads: 2
record:
  env:
    id: point_maze_camera:point_maze_example/PointMazeCamera-v0
    image_key: image
    state_key: state
    state_names: [x, y, vx, vy]
    action_names: [force_x, force_y]
    fps: 20
  pilot:
    name: expert
  dataset:
    task: "Roll the ball to the red goal without touching a wall."
    robot_type: point_maze
    float_copy: false
    video: false
  augment:
    enabled: true
    mode: policy
    policy: "{learner}"
    start_probability: 1.0   # the learner takes the stick at the first step ...
    warmup_steps: 0
    min_steps: 200           # ... and keeps it to the episode's end (200 steps at most)
    max_steps: 200
  episodes: 200
  workers: 2

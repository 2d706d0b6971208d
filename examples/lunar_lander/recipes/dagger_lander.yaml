# The Lunar Lander guardian f_G (`guardian_lander_cfc`): behaviour cloning on the pad-aware
# expert's landings, then one DAgger round (guardian_policy/training/dagger.py) in which the
# cloned guardian flies whole episodes and the expert labels every frame.
#
#   export GUARDIAN_POLICY_ENV_MODULES=lunar_lander_pad PYTHONPATH=examples/lunar_lander
#   guardian-policy record examples/lunar_lander/recipes/record_lander_expert.yaml
#   guardian-policy record examples/lunar_lander/recipes/record_lander_expert.yaml --episodes=320 \
#       --seed=20080 --workers=2 --dataset.root=data_local/lander_expert_more --dataset.repo_id=local/lander_expert_more
#   guardian-policy dagger examples/lunar_lander/recipes/dagger_lander.yaml
#   python -m guardian_policy.training.export runs/guardian_lander_cfc_dagger guardian_lander_cfc \
#       --destination examples/lunar_lander
#
# Round 0 trains runs/guardian_lander_{head} on the expert's 400 landings (seeds 20000..20399,
# 3000 steps). Round k records data_local/lander_dagger_k (the env's DAgger seeds
# 22000 + 100 (k - 1) .., 100 episodes: the round k - 1 guardian flies from the first step to
# the end, the expert's action is stored as the label of every frame) and trains
# runs/guardian_lander_{head}_dagger (k = 1) / _daggerk from round k - 1 on the expert's
# landings plus recordings 1..k (1000 steps). Each round's checkpoint is the one that lands
# most often on the validation seeds 21000..21019 (ties: the lower validation loss).
# --rounds=N runs N rounds; a killed run resumes.
name: guardian_lander_{head}
output_root: runs
recordings: data_local/lander_dagger
rounds: 1                  # round 1 already lands as the expert does (README)
first_seed: 22000          # the EnvSpec's DAgger seeds 22000..22999
seeds_per_round: 100
round_overrides:
  1: [--train.steps=1000]  # the DAgger rounds' budget, from round k - 1's weights
train:
  policy:
    # Neither preset fits 64x96: "canyon" (stride 1, 2, 1) leaves 27x43x32 = 37k features
    # (a 2.4M-weight dense layer), "drone" (made for 144x256) leaves 1x3. Four layers, three of
    # stride 2, leave 4x8x16 = 512 features: one feature column per 2.75 m of the 22 m view,
    # the pad (4 m) still resolved. VisualBackProp runs over the four.
    preset: null
    conv_layers: [[16, 5, 2], [32, 3, 2], [32, 3, 2], [16, 3, 1]]
    dense_units: 64
    image_shape: [3, 64, 96]
    head: cfc
    hidden_size: 32
    cfc_mode: default
    cfc_backbone_units: 64
    cfc_backbone_layers: 1
    fps: 50.0
    # the lander's own instruments, gymnasium's 8-vector (STATE_KEYS): x and y are measured
    # from the viewport's centre and the fixed pad height, never from the pad; where the pad
    # is, the guardian must see in the image
    state_indices: [0, 1, 2, 3, 4, 5, 6, 7]
    action_dim: 2
    action_low: [-1.0, -1.0]
    action_high: [1.0, 1.0]
  data:
    root: data_local/lander_expert
    extra_roots: [data_local/lander_expert_more]
    image_name: image
    seq_len: 32
    stride: 16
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
    episodes: 20
    first_seed: 21000
    env_id: lunar_lander_pad:lunar_lander_example/LunarLanderPad-v0
    env_kwargs: {}
    observation_key: image
    metric: success_rate
    val_batches: 10
  steps: 3000
  batch_size: 32
  seed: 0
  log_every: 20
  save_every: 250
  keep_last: 20
  num_threads: 2
record:
  env:
    id: lunar_lander_pad:lunar_lander_example/LunarLanderPad-v0
    image_key: image
    state_key: state
    state_names: [x, y, vx, vy, angle, angular_velocity, left_leg, right_leg]
    action_names: [main, lateral]
    fps: 50
  pilot:
    name: expert
  dataset:
    task: "Land the lander on the pad between the flags."
    robot_type: lunar_lander
    float_copy: false
    video: false
  augment:
    enabled: true
    mode: policy
    policy: "{learner}"
    start_probability: 1.0   # the learner takes the stick at the first step ...
    warmup_steps: 0
    min_steps: 1000          # ... and keeps it to the episode's end (1000 steps at most)
    max_steps: 1000
  episodes: 100
  workers: 2

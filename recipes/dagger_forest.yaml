# DAgger for the ForestTarget guardian: behaviour cloning on all of the expert's flights to
# the red chair, then DAgger rounds (guardian_policy/training/dagger.py) in which the cloned
# guardian flies whole flights and the expert labels every frame. It does not make the
# shipped `forest_cfc` (recipes/guardian_forest_cfc.yaml, 0.42 success): its rounds flew
# worse (held-out seeds 0..47, the experiment's start/season schedule, this machine):
#
#   round                                       success   crash   timeout   mean max(d)
#   0: cloning on 192 flights, 1200 steps        6.2%     93.8%     0.0%      4.6 m
#   1: + 96 learner flights, 800 steps            0.0%     79.2%    20.8%     18.3 m
#
# (the learner flights: 94 of 96 crashed, 12,189 frames; hub_card.md has what this suggests)
#
#   guardian-policy record recipes/record_forest_expert.yaml --workers=2
#   OMP_NUM_THREADS=1 guardian-policy dagger recipes/dagger_forest.yaml
#   python -m guardian_policy.training.evaluation runs/guardian_forest_cfc_dagger \
#       --env-id guardian_policy/ForestTarget-v0 --first-seed 0 --episodes 48 \
#       --reset-options "$(python -c 'import json; from guardian_policy.envs.forest.spec import FOREST_SPEC; print(json.dumps([FOREST_SPEC.options_for(s) for s in range(12)]))')"
#
# Round 0 trains runs/guardian_forest_{head} on the expert's 192 flights (seeds 3000..3191,
# 1200 steps). Round k records data_local/forest_dagger_k (the env's DAgger seeds
# 4000 + 100 (k - 1) .., 96 flights on the recording's start/season schedule: the round k - 1
# guardian flies from the first step to the end, the expert's command is the label of every
# frame) and trains runs/guardian_forest_{head}_dagger (k = 1) / _daggerk from round k - 1 on
# the expert's flights plus recordings 1..k (800 steps). Each round's checkpoint is the one
# that reaches the chair most often on the validation seeds 5100..5107 (ties: the lower
# validation loss). --rounds=N runs N rounds; a killed run resumes.
#
# Time on this 2-core CPU with one thread: round 0 48 min (2.2 s per step of 8 windows x 16
# frames of 3x144x256 beside another training), the DAgger recording 5 min (2 workers),
# round 1 15 min (0.9 s per step alone); a closed-loop evaluation of 8 validation flights
# 1-3 min.
name: guardian_forest_{head}
output_root: runs
recordings: data_local/forest_dagger
rounds: 1
first_seed: 4000           # the EnvSpec's DAgger seeds 4000..4999
seeds_per_round: 100
round_overrides:
  1: [--train.steps=800, --train.eval.every=400]   # the DAgger rounds' budget, from round k - 1's weights
train:
  policy:
    preset: drone
    image_shape: [3, 144, 256]
    head: cfc
    hidden_size: 32
    cfc_mode: default
    cfc_backbone_units: 64
    cfc_backbone_layers: 1
    fps: 10.0
    # the drone's own instruments (velocities, attitude, yaw rate), never the chair's place:
    # v_forward, v_right, v_up, roll, pitch, yaw_rate of ForestTarget's state vector
    # (STATE_KEYS); target_forward/right, yaw_to_target and distance are left out (the
    # guardian must find the chair in the image), and so is the height (its place, as the
    # canyon recipes leave out the altitude)
    state_indices: [3, 4, 5, 6, 7, 9]
    action_dim: 4
    action_low: [-1.0, -1.0, -1.0, -1.0]
    action_high: [1.0, 1.0, 1.0, 1.0]
  data:
    root: data_local/forest_expert   # recipes/record_forest_expert.yaml
    image_name: image                # observation.images.image (AV1 video, decoded once into memory)
    # 10 Hz: a 1.6 s window, a new one every 0.8 s, 0.2 s of state warm-up out of the loss
    seq_len: 16
    stride: 8
    burn_in: 2
    val_fraction: 0.1
    split_seed: 0
    num_workers: 0
  augment:
    noise_std: 0.01              # camera noise on RGB in [0, 1]
    brightness: 0.2              # per-sequence jitter: the seasons' light already varies
    contrast: 0.2
    saturation: 0.2              # mild: the chair stays red
  optim:
    lr: 0.001
    weight_decay: 0.0001
    warmup_steps: 40
    min_lr_ratio: 0.05
    grad_clip: 1.0
  eval:
    every: 400
    episodes: 8
    # 5100..5107: the env's validation seeds, disjoint from the recording, DAgger and
    # test / experiment seeds
    first_seed: 5100
    env_id: guardian_policy/ForestTarget-v0
    env_kwargs: {resolution: [144, 256], control_rate: 10.0}
    observation_key: image
    # episode i takes entry i % 12 (the recording's schedule): every start point meets
    # every season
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
    metric: success_rate
    val_batches: 10
  steps: 1200
  batch_size: 8
  seed: 0
  log_every: 10
  save_every: 100
  keep_last: 20
  num_threads: 1
record:
  env:
    id: guardian_policy/ForestTarget-v0
    kwargs:
      resolution: [144, 256]
      control_rate: 10.0
    image_key: image
    state_key: state
    state_names: [target_forward, target_right, height, v_forward, v_right, v_up,
                  roll, pitch, yaw_to_target, yaw_rate, distance]
    action_names: [vx, vy, vz, yaw_rate]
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
    task: "Fly the quadrotor through the forest to the red chair; avoid trees and the ground."
    robot_type: hummingbird
    float_copy: false
    video: true
    vcodec: libsvtav1
  augment:
    enabled: true
    mode: policy
    policy: "{learner}"
    start_probability: 1.0   # the learner takes the stick at the first step ...
    warmup_steps: 0
    min_steps: 600           # ... and keeps it to the flight's end (60 s at 10 Hz at most)
    max_steps: 600
  episodes: 96
  workers: 2

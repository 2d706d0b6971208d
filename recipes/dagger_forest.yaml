# DAgger for the ForestTarget guardian: behaviour cloning on all of the expert's flights to
# the red chair (round 0: recipes/guardian_forest_cfc.yaml, the shipped `forest_cfc`), then
# DAgger rounds (guardian_policy/training/dagger.py) in which the expert flies and, in bursts,
# the round k - 1 guardian takes the stick for 1-4 s while the expert's command stays the
# label of every frame. Round 1 did not beat round 0 (held-out seeds 0..47, the experiment's
# start/season schedule, 72x128, this machine), so round 0 is what ships:
#
#   round                                              validation   held-out success   crash
#   0: cloning on 192 flights, 3600 steps (forest_cfc)    8 of 12       60.4% (29/48)    39.6%
#   1: + 96 burst flights (16,041 frames), 2400 steps     7 of 12       58.3% (28/48)    41.7%
#
# (an earlier form, in which the learner flew whole flights from the first step, did worse
# still at 144x256: 94 of its 96 recorded flights crashed and round 1 reached the chair in
# none of 48; docs/model_card_log.md)
#
#   guardian-policy record recipes/record_forest_expert.yaml
#   OMP_NUM_THREADS=1 guardian-policy dagger recipes/dagger_forest.yaml
#   python -m guardian_policy.training.evaluation runs/guardian_forest_cfc_dagger \
#       --env-id guardian_policy/ForestTarget-v0 --env-kwargs '{"resolution": [72, 128], "control_rate": 10.0}' \
#       --first-seed 0 --episodes 48 \
#       --reset-options "$(python -c 'import json; from guardian_policy.envs.forest.spec import FOREST_SPEC; print(json.dumps([FOREST_SPEC.options_for(s) for s in range(12)]))')"
#
# Round 0 trains runs/guardian_forest_{head} as the shipped recipe does. Round k records
# data_local/forest_dagger72_k (the env's DAgger seeds 4100 + 100 (k - 1) .., 96 flights on the
# recording's start/season schedule; a burst starts with probability 0.03 a step, about every
# 3 s of expert flight, after the first second) and trains runs/guardian_forest_{head}_dagger
# (k = 1) / _daggerk from round k - 1 on the expert's flights plus recordings 1..k (2400
# steps). Each round's checkpoint is the one that reaches the chair most often on the
# validation seeds 5100..5111 (ties: the lower validation loss). --rounds=N runs N rounds; a
# killed run resumes.
#
# Time on this 2-core CPU with one thread: round 0 44 min, the DAgger recording 4 min 39 s
# (1 worker), round 1 27 min beside another training.
name: guardian_forest_{head}
output_root: runs
recordings: data_local/forest_dagger72
rounds: 1
first_seed: 4100           # in the EnvSpec's DAgger seeds 4000..4999 (4000.. hold the earlier whole-flight round)
seeds_per_round: 100
round_overrides:
  1: [--train.steps=2400]   # the DAgger rounds' budget, from round k - 1's weights
train:
  policy:   # recipes/guardian_forest_cfc.yaml's (why 72x128 and the image alone: there)
    preset: null
    image_shape: [3, 72, 128]
    conv_layers: [[24, 5, 2], [36, 5, 2], [48, 3, 2], [64, 3, 1], [16, 3, 1]]
    dense_units: 128
    head: cfc
    hidden_size: 32
    cfc_mode: default
    cfc_backbone_units: 64
    cfc_backbone_layers: 1
    fps: 10.0
    state_indices: []
    action_dim: 4
    action_low: [-1.0, -1.0, -1.0, -1.0]
    action_high: [1.0, 1.0, 1.0, 1.0]
  data:
    root: data_local/forest_expert_72   # recipes/record_forest_expert.yaml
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
    every: 600
    episodes: 12
    # 5100..5111: the env's validation seeds, disjoint from the recording, DAgger and
    # test / experiment seeds
    first_seed: 5100
    env_id: guardian_policy/ForestTarget-v0
    env_kwargs: {resolution: [72, 128], control_rate: 10.0}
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
  steps: 3600
  batch_size: 16
  seed: 0
  log_every: 10
  save_every: 300
  keep_last: 20
  num_threads: 1
record:
  env:
    id: guardian_policy/ForestTarget-v0
    kwargs:
      resolution: [72, 128]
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
    start_probability: 0.03  # a burst about every 3 s of expert flight ...
    warmup_steps: 10         # ... after the first second ...
    min_steps: 10            # ... of 1-4 s of the learner
    max_steps: 40
  episodes: 96
  workers: 1

# The ForestTarget guardian f_G (`forest_cfc`): five conv layers for a 3x72x128 RGB image ->
# dense -> CfC -> 4 commands (vx, vy, vz, yaw rate), from the image alone, behaviour-cloned on
# the expert's 192 flights to the red chair (recipes/record_forest_expert.yaml, seeds
# 3000..3191, 35,593 frames at 10 Hz, closed-loop recovery augmentation on).
#
#   guardian-policy record recipes/record_forest_expert.yaml
#   OMP_NUM_THREADS=1 guardian-policy train recipes/guardian_forest_cfc.yaml
#   python -m guardian_policy.training.evaluation runs/guardian_forest_cfc --env-id guardian_policy/ForestTarget-v0 \
#       --env-kwargs '{"resolution": [72, 128], "control_rate": 10.0}' --first-seed 0 --episodes 48 \
#       --reset-options "$(python -c 'import json; from guardian_policy.envs.forest.spec import FOREST_SPEC; print(json.dumps([FOREST_SPEC.options_for(s) for s in range(12)]))')" \
#       --json heldout.json
#   python -m guardian_policy.training.export runs/guardian_forest_cfc forest_cfc --test-json heldout.json
#
# Why 72x128 and the image alone (docs/model_card_log.md has the tables): at 72x128 the same
# budget reached the chair in 60.4% of the held-out flights (29 of 48) against 41.7% for the
# drone preset at 144x256 (Fisher p = 0.10), and the camera renders 3.6-3.9x faster
# (guardian-policy bench forest); given the drone's instruments as well, it reached it in
# only 29.2% (p = 0.004 against the image alone; the validation flights ranked them the
# same way). The conv stack keeps the drone preset's filters with the third kernel at 3
# (a 3x10 last map at 72x128, where the preset's 5x5 would leave 1x5).
#
# Budget: 3600 steps x 16 windows x 16 frames (~26 passes over the 4,004 training windows),
# 0.7 s a step on one thread of this 2-core CPU, 44 min with six closed-loop evaluations
# (every 600 steps) of 12 validation flights, about 40 s each. Start-up (decoding the 35,593
# AV1 frames into 1 GB of uint8) ~30 s.
policy:
  preset: null
  image_shape: [3, 72, 128]
  conv_layers: [[24, 5, 2], [36, 5, 2], [48, 3, 2], [64, 3, 1], [16, 3, 1]]   # (filters, kernel, stride)
  dense_units: 128
  head: cfc
  hidden_size: 32
  cfc_mode: default
  cfc_backbone_units: 64
  cfc_backbone_layers: 1
  fps: 10.0
  # none of ForestTarget's state vector: the chair is found in the image, and the drone's
  # own instruments (velocities, attitude, yaw rate) made the clone fly worse (above)
  state_indices: []
  action_dim: 4
  action_low: [-1.0, -1.0, -1.0, -1.0]
  action_high: [1.0, 1.0, 1.0, 1.0]
data:
  root: data_local/forest_expert_72
  image_name: image            # observation.images.image (AV1 video, decoded once into memory)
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
  # 5100..5111: disjoint from the recording seeds 3000..3191, the test / experiment
  # seeds 0..99, the canyon's validation 5000..5099 and the expert's tuning (>= 10000)
  first_seed: 5100
  env_id: guardian_policy/ForestTarget-v0
  env_kwargs: {resolution: [72, 128], control_rate: 10.0}
  observation_key: image
  # episode i takes entry i % 12 (the recording's schedule): every start point meets
  # every season once in the 12 validation flights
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
output_dir: runs/guardian_forest_cfc
steps: 3600
batch_size: 16
seed: 0
log_every: 10
save_every: 300
keep_last: 20
num_threads: 1

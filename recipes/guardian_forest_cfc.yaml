# The ForestTarget guardian f_G (`forest_cfc`): the drone preset conv backbone (5 layers for
# 3x144x256 RGB) -> dense -> CfC -> 4 commands (vx, vy, vz, yaw rate), behaviour-cloned on
# the expert's flights to the red chair (the first 96 flights of
# recipes/record_forest_expert.yaml, seeds 3000..3095, 17,300 frames at 10 Hz, closed-loop
# recovery augmentation on).
#
#   guardian-policy record recipes/record_forest_expert.yaml --workers=2 --episodes=96
#   OMP_NUM_THREADS=1 guardian-policy train recipes/guardian_forest_cfc.yaml
#   python -m guardian_policy.training.export runs/guardian_forest_cfc forest_cfc
#
# Budget, sized for about 35 minutes on this 2-core CPU: 1100 steps x 8 windows x 16 frames
# (~141k frames, ~4.5 passes over the 1,968 training windows) + 4 closed-loop evaluations
# (every 275 steps) of 4 validation flights. Step time measured on the full dataset, 5
# steps at the recipe's batch size (the CPU shared with another job, load average ~3):
#
#   OMP_NUM_THREADS=2 guardian-policy train recipes/guardian_forest_cfc.yaml --steps=5 \
#       --log_every=1 --eval.every=0 --eval.episodes=1 "--eval.env_kwargs={max_time: 2.0}" \
#       --eval.val_batches=1 --output_dir=/tmp/forest_measure --overwrite=true
#
#   samples_per_s 5.1-5.9 (mean 5.4 windows/s) = 0.68 steps/s = 1.47 s/step with
#   num_threads 1 (on synthetic batches 2 threads took 2.98 s/step against 2.04 s for 1:
#   1 thread, as for the canyon). 1100 steps: ~27 min. Start-up (decoding the 17,300 AV1
#   frames into 2 GB of uint8; peak RSS 8.8 GB) ~40 s. A validation flight costs ~28 ms per
#   0.1 s control step (render + forward), at most 600 steps (60 s): <= 70 s per evaluation
#   plus ~10 s of validation loss, <= 5.5 min for the four. Total <= ~33 min.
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
  root: data_local/forest_expert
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
  every: 275
  episodes: 4
  # 5100..5103: disjoint from the recording seeds 3000..3095, the test / experiment
  # seeds 0..99, the canyon's validation 5000..5099 and the expert's tuning (>= 10000)
  first_seed: 5100
  env_id: guardian_policy/ForestTarget-v0
  env_kwargs: {resolution: [144, 256], control_rate: 10.0}
  observation_key: image
  # episode i takes entry i % 12 (the recording's schedule): every start point meets
  # every season; the 4 validation flights are starts 0-3 in spring, autumn, winter, spring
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
steps: 1100
batch_size: 8
seed: 0
log_every: 10
save_every: 100
num_threads: 1

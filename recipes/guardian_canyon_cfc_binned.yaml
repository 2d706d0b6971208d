# The CfC guardian with a binned (multimodal) action head, trained from scratch on the expert's
# flights and both DAgger rounds (data_local/canyon_expert, canyon_dagger_1, canyon_dagger_2; see
# recipes/guardian_canyon_cfc_dagger2.yaml for how they are recorded).
#
#   guardian-policy train recipes/guardian_canyon_cfc_binned.yaml
policy:
  preset: canyon
  image_shape: [3, 19, 33]
  head: cfc
  # a distribution over 21 stick positions per axis, decoded at its strongest mode: near a
  # pillar the expert's full left and full right are both in the data, and MSE averages them
  action_head: binned
  action_bins: 21
  bin_decode_window: 2
  hidden_size: 32
  cfc_mode: default
  cfc_backbone_units: 64
  cfc_backbone_layers: 1
  fps: 20.0
  # the aircraft's instruments (air data and attitude), never its place in the canyon:
  # airspeed, roll, pitch, flight_path_angle, roll_rate, pitch_rate of the env state vector
  state_indices: [0, 2, 3, 6, 7, 8]
data:
  root: data_local/canyon_expert
  extra_roots: [data_local/canyon_dagger_1, data_local/canyon_dagger_2]
  seq_len: 32
  stride: 16
  burn_in: 4
  val_fraction: 0.1
  split_seed: 0
  num_workers: 0
augment:
  noise_std: 0.02
optim:
  lr: 0.001
  weight_decay: 0.0001
  warmup_steps: 50
  min_lr_ratio: 0.05
  grad_clip: 1.0
eval:
  every: 1000
  episodes: 5
  first_seed: 5000
  env_id: guardian_policy/CanyonRun-v0
  env_kwargs: {mode: regular, aircraft: f16, control_rate: 20.0}
  metric: reward
  val_batches: 20
output_dir: runs/guardian_canyon_cfc_binned
steps: 5000
batch_size: 32
seed: 0
log_every: 20
save_every: 250
num_threads: 2

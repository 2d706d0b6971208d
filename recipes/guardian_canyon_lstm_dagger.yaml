# DAgger round 1 of the LSTM baseline: recipes/guardian_canyon_lstm.yaml (round 0, plain behaviour
# cloning) continued on the expert's flights plus the expert's labels on the states the round-0
# CfC flew into (recipes/record_canyon_dagger.yaml). The CfC and the LSTM get the same data and
# the same budget (3000 + 2000 steps); the DAgger flights are the CfC's for both.
#
#   guardian-policy record recipes/record_canyon_expert.yaml --workers=2
#   guardian-policy train recipes/guardian_canyon_lstm.yaml
#   guardian-policy record recipes/record_canyon_dagger.yaml          # learner: runs/guardian_canyon_cfc_m40
#   guardian-policy train recipes/guardian_canyon_lstm_dagger.yaml
#   python -m guardian_policy.training.export runs/guardian_canyon_lstm_m40_dagger canyon_lstm
policy:
  preset: canyon
  image_shape: [3, 19, 33]
  head: lstm
  hidden_size: 32
  cfc_mode: default
  cfc_backbone_units: 64
  cfc_backbone_layers: 1
  fps: 20.0
  # the aircraft's instruments (air data and attitude), never its place in the canyon:
  # airspeed, roll, pitch, flight_path_angle, roll_rate, pitch_rate of the env state vector
  state_indices: [0, 2, 3, 6, 7, 8]
data:
  root: data_local/canyon_expert_m40
  extra_roots: [data_local/canyon_dagger_m40_1]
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
  every: 500
  episodes: 5
  first_seed: 5000
  env_id: guardian_policy/CanyonRun-v0
  env_kwargs: {mode: regular, aircraft: f16, control_rate: 20.0}
  metric: reward
  val_batches: 20
output_dir: runs/guardian_canyon_lstm_m40_dagger
init_from: runs/guardian_canyon_lstm_m40
steps: 2000
batch_size: 32
seed: 0
log_every: 20
save_every: 250
num_threads: 1

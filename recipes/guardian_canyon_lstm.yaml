# The paper's LSTM baseline: the guardian recipe with an LSTM head, behaviour-cloned on the expert's
# flights (recipes/record_canyon_expert.yaml, seeds 1000..1087, closed-loop augmentation on).
#
#   guardian-policy record recipes/record_canyon_expert.yaml --workers=2
#   guardian-policy train recipes/guardian_canyon_lstm.yaml
#   python -m guardian_policy.training.export runs/guardian_canyon_lstm_m40 canyon_lstm
#
# Budget, sized for this 2-core CPU: 800 steps x 32 windows x 32 frames (~0.8M frames,
# ~5 min at ~100 windows/s with 1 thread on an idle CPU) + 4 closed-loop evaluations on 3 validation
# seeds (5000..5002, disjoint from the test seeds 0..99): the same data and budget as
# recipes/guardian_canyon_cfc.yaml. cfc_* fields are unused by the LSTM head.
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
output_dir: runs/guardian_canyon_lstm_m40
steps: 3000
batch_size: 32
seed: 0
log_every: 20
save_every: 250
num_threads: 1

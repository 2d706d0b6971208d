# DAgger round 2 of the CfC guardian: round 1 (recipes/guardian_canyon_cfc_dagger.yaml) continued on
# the expert's flights, DAgger round 1 and DAgger round 2, whose learner is the round-1 CfC. Same
# data and budget for the CfC and the LSTM (3000 + 2000 + 2000 steps); this round keeps an
# exponential moving average of the weights and flies and saves it. The full pipeline:
#
#   guardian-policy record recipes/record_canyon_expert.yaml --workers=2
#   guardian-policy train recipes/guardian_canyon_cfc.yaml                       # round 0: plain cloning
#   guardian-policy record recipes/record_canyon_dagger.yaml                    # learner runs/guardian_canyon_cfc_m40
#   guardian-policy train recipes/guardian_canyon_cfc_dagger.yaml                # round 1
#   guardian-policy record recipes/record_canyon_dagger.yaml --seed=1300 \
#       --augment.policy=runs/guardian_canyon_cfc_m40_dagger --dataset.root=data_local/canyon_dagger_m40_2 \
#       --dataset.repo_id=local/canyon_dagger_m40_2
#   guardian-policy train recipes/guardian_canyon_cfc_dagger2.yaml               # round 2
#
# Rounds 3 to 5 follow: recipes/guardian_canyon_cfc_dagger3.yaml .. _dagger5.yaml (round 5 ships).
policy:
  preset: canyon
  image_shape: [3, 19, 33]
  head: cfc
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
  extra_roots: [data_local/canyon_dagger_m40_1, data_local/canyon_dagger_m40_2]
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
  ema_decay: 0.998      # round 2 flies (and saves) the weights' moving average
eval:
  every: 500
  episodes: 5
  first_seed: 5000
  env_id: guardian_policy/CanyonRun-v0
  env_kwargs: {mode: regular, aircraft: f16, control_rate: 20.0}
  metric: reward
  val_batches: 20
output_dir: runs/guardian_canyon_cfc_m40_dagger2
init_from: runs/guardian_canyon_cfc_m40_dagger
steps: 2000
batch_size: 32
seed: 0
log_every: 20
save_every: 250
num_threads: 1

# The pilot-imitation network f_R: the guardian's architecture (canyon conv backbone ->
# dense -> CfC) behaviour-cloned on one simulated pilot profile's flights, so that its
# VisualBackProp map can stand in for that pilot's attention when no eye tracker is used.
#
#   guardian-policy record recipes/record_canyon_pilot.yaml          # profile: intermediate
#   guardian-policy train recipes/pilot_imitation_canyon.yaml
#   python -m guardian_policy.training.export runs/pilot_imitation_canyon canyon_pilot_intermediate
#
# Data: 50 flights of the `intermediate` profile (seeds 2000..2049, no perturbations: f_R
# must imitate the pilot as it flies). Budget: 600 steps x 32 windows x 32 frames on this
# 2-core CPU; closed-loop validation on seeds 5000..5002 picks the checkpoint, which for a
# pilot model measures how well the imitation flies, not how well it imitates.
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
  root: data_local/canyon_pilot_intermediate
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
  every: 400
  episodes: 5
  first_seed: 5000
  env_id: guardian_policy/CanyonRun-v0
  env_kwargs: {mode: regular, aircraft: f16, control_rate: 20.0}
  metric: reward
  val_batches: 20
output_dir: runs/pilot_imitation_canyon
steps: 2000
batch_size: 32
seed: 0
log_every: 20
save_every: 250
num_threads: 1

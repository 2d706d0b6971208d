# The Lunar Lander's pilot-imitation network f_R: the guardian's architecture
# (dagger_lander.yaml: 4 conv layers -> dense 64 -> CfC) behaviour-cloned on the
# `intermediate` simulated pilot's landings, so that its VisualBackProp map can stand in for
# that pilot's attention where no eye tracker is used (attention_gated_saliency).
#
#   export GUARDIAN_POLICY_ENV_MODULES=lunar_lander_pad PYTHONPATH=examples/lunar_lander
#   guardian-policy record examples/lunar_lander/recipes/record_lander_pilot.yaml
#   guardian-policy train examples/lunar_lander/recipes/pilot_imitation_lander.yaml
#   python -m guardian_policy.training.export runs/pilot_imitation_lander \
#       examples/lunar_lander/lander_pilot_intermediate
#
# Data: 50 landings of the profile (seeds 23000..23049, no perturbations). The checkpoint is
# picked by the validation loss (how well f_R imitates), not by flying: a pilot model that
# flies better than its pilot imitates it worse.
policy:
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
  state_indices: [0, 1, 2, 3, 4, 5, 6, 7]
  action_dim: 2
  action_low: [-1.0, -1.0]
  action_high: [1.0, 1.0]
data:
  root: data_local/lander_pilot_intermediate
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
  every: 200
  episodes: 0
  env_id: lunar_lander_pad:lunar_lander_example/LunarLanderPad-v0
  env_kwargs: {}
  observation_key: image
  val_batches: 0
output_dir: runs/pilot_imitation_lander
steps: 1000
batch_size: 32
seed: 0
log_every: 20
save_every: 200
num_threads: 1

# The Lunar Lander guardian f_G (`guardian_lander_cfc`): a 4-layer conv backbone sized for
# the 3x64x96 image -> dense 64 -> CfC (32 units) -> 2 actions (main, lateral),
# behaviour-cloned on the pad-aware expert's landings
# (examples/lunar_lander/recipes/record_lander_expert.yaml: seeds 20000..20079).
#
#   export GUARDIAN_POLICY_ENV_MODULES=lunar_lander_pad PYTHONPATH=examples/lunar_lander
#   guardian-policy record examples/lunar_lander/recipes/record_lander_expert.yaml
#   guardian-policy train examples/lunar_lander/recipes/guardian_lander_cfc.yaml
#
# Budget, measured on this one core (AMD EPYC): 30 steps at batch 16 gave 65 windows/s;
# at batch 32 the run held 53 windows/s (1.7 steps/s): 2,500 steps x 32 windows (~46
# passes over the 1,720 training windows) took 25 min 50 s wall, start-up ~25 s.
#
# Closed-loop validation is off in the trainer (eval.episodes: 0; the checkpoint is picked
# by validation loss), as the measured run had it; the trainer's eval accepts the EnvSpec's
# validation seeds 21000..21199 (--eval.episodes=20 --eval.first_seed=21000). The README's
# "The guardian" flies the checkpoints on those seeds with fly_guardian.py.
policy:
  # Neither preset fits 64x96: "canyon" (stride 1, 2, 1) leaves 27x43x32 = 37k features
  # (a 2.4M-weight dense layer), "drone" (made for 144x256) leaves 1x3. Four layers, three of
  # stride 2, leave 4x8x16 = 512 features: one feature column per 2.75 m of the 22 m view,
  # the pad (4 m) still resolved. VisualBackProp runs over the four.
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
  # the lander's own instruments, gymnasium's 8-vector (STATE_KEYS): x and y are measured
  # from the viewport's centre and the fixed pad height, never from the pad; where the pad
  # is, the guardian must see in the image
  state_indices: [0, 1, 2, 3, 4, 5, 6, 7]
  action_dim: 2
  action_low: [-1.0, -1.0]
  action_high: [1.0, 1.0]
data:
  root: data_local/lander_expert
  image_name: image            # observation.images.image (8-bit PNG frames)
  # 50 Hz: a 0.64 s window, a new one every 0.32 s, 0.08 s of state warm-up out of the loss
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
  every: 500
  episodes: 0
  env_id: lunar_lander_pad:lunar_lander_example/LunarLanderPad-v0
  env_kwargs: {}
  observation_key: image
  metric: success_rate
  val_batches: 10
output_dir: runs/guardian_lander_cfc
steps: 2500
batch_size: 32
seed: 0
log_every: 20
save_every: 250
keep_last: 20
num_threads: 1

# The maze's pilot-imitation network f_R: the guardian's architecture (dagger_maze.yaml:
# 4 conv layers -> dense 64 -> CfC) behaviour-cloned on the `veteran` simulated pilot's
# episodes, so that its VisualBackProp map can stand in for that pilot's attention where no
# eye tracker is used (attention_gated_saliency).
#
#   export GUARDIAN_POLICY_ENV_MODULES=point_maze_camera PYTHONPATH=examples/point_maze
#   guardian-policy record examples/point_maze/recipes/record_maze_pilot.yaml
#   guardian-policy train examples/point_maze/recipes/pilot_imitation_maze.yaml
#   python -m guardian_policy.training.export runs/pilot_imitation_maze maze_pilot_veteran \
#       --destination examples/point_maze
#
# Data: 200 episodes of the profile (seeds 23000..23199, no perturbations). The checkpoint
# is picked by the validation loss (how well f_R imitates), not by flying: a pilot model
# that flies better than its pilot imitates it worse.
policy:
  preset: null
  conv_layers: [[16, 5, 2], [32, 3, 2], [32, 3, 1], [16, 3, 1]]
  dense_units: 64
  image_shape: [3, 64, 64]
  head: cfc
  hidden_size: 32
  cfc_mode: default
  cfc_backbone_units: 64
  cfc_backbone_layers: 1
  fps: 20.0
  state_indices: [0, 1, 2, 3]
  action_dim: 2
  action_low: [-1.0, -1.0]
  action_high: [1.0, 1.0]
data:
  root: data_local/maze_pilot_veteran
  image_name: image
  seq_len: 16   # 0.8 s: the state holds the velocity, an episode lasts 2-5 s
  stride: 8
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
  every: 100
  episodes: 0
  env_id: point_maze_camera:point_maze_example/PointMazeCamera-v0
  env_kwargs: {}
  observation_key: image
  val_batches: 0
output_dir: runs/pilot_imitation_maze
steps: 600
batch_size: 32
seed: 0
log_every: 20
save_every: 100
num_threads: 2

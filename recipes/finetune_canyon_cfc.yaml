# guardian-policy finetune recipes/finetune_canyon_cfc.yaml
# Closed-loop fine-tuning of the shipped canyon_cfc: PPO with an asymmetric critic and the
# privileged expert's labels as a guide (guardian_policy.training.finetune). Fields and their
# meaning: guardian_policy/training/finetune_config.py.
init_from: canyon_cfc
output_dir: runs/finetune_canyon_cfc
iterations: 100
seed: 0
save_every: 5
collect:
  env_id: guardian_policy/CanyonRun-v0
  env_kwargs: {mode: regular, aircraft: f16, control_rate: 20.0}
  num_envs: 2
  parallel: true
  vectorized: false
  workers: 2
  frames_per_batch: 2048
  first_seed: 100000
  crash_penalty: 5.0
ppo:
  gamma: 0.995
  lmbda: 0.95
  clip_epsilon: 0.1
  epochs: 4
  sequence_length: 32
  minibatch_sequences: 16
  actor_lr: 3.0e-5
  critic_lr: 1.0e-3
  critic_warmup: 3
  init_scale: 0.1
# guidance: KL to the cloned policy (anchor_weight), no online teacher term (weight 0): of the
# three settings measured (docs/finetune_log.md), the teacher's MSE (A) and NLL (B) let the
# guardian drift from what cloning taught; the anchor (C) held it.
teacher:
  loss: nll
  weight: 0.0
  decay: 0.98
  min_weight: 0.05
  anchor_weight: 1.0
eval:
  env_id: guardian_policy/CanyonRun-v0
  env_kwargs: {mode: regular, aircraft: f16, control_rate: 20.0}
  first_seed: 5000
  episodes: 40
  every: 15
  metric: crash_rate

# The forest's pilot-imitation network f_R (`forest_pilot_intermediate`): forest_cfc's conv
# stack and CfC (3x72x128 RGB -> five conv layers -> dense -> CfC -> 4 commands), plus the
# drone's instruments, behaviour-cloned on the `intermediate` profile's flights, so that its
# VisualBackProp map can stand in for that pilot's attention (the experiment's
# attention_gated_saliency condition).
#
#   guardian-policy record recipes/record_forest_pilot.yaml
#   OMP_NUM_THREADS=1 guardian-policy train recipes/pilot_imitation_forest.yaml
#   python -m guardian_policy.training.evaluation runs/pilot_imitation_forest --env-id guardian_policy/ForestTarget-v0 \
#       --env-kwargs '{"resolution": [72, 128], "control_rate": 10.0}' --first-seed 0 --episodes 48 \
#       --reset-options "$(python -c 'import json; from guardian_policy.envs.forest.spec import FOREST_SPEC; print(json.dumps([FOREST_SPEC.options_for(s) for s in range(12)]))')" \
#       --json heldout.json
#   python -m guardian_policy.training.export runs/pilot_imitation_forest forest_pilot_intermediate --test-json heldout.json
#
# Data: 48 flights (seeds 3200..3247, the expert recording's start/season schedule, no
# perturbations: f_R imitates the pilot as it flies), 18,030 frames. Budget: 1200 steps x 16
# windows x 16 frames (0.65 s per step on one thread, ~15 min with the two evaluations);
# closed-loop validation on 5100..5107 picks the checkpoint (how well the imitation flies;
# ties, as when none reaches the chair, go to the lower validation loss).
#
# Unlike forest_cfc it reads the instruments: the person's cruise speed is drawn per flight
# (ForestTeleoperator), and from the image alone the clone could not tell it: its validation
# loss stayed at 0.025 over 1800 steps, against 0.005 with the instruments.
policy:
  preset: null
  image_shape: [3, 72, 128]
  conv_layers: [[24, 5, 2], [36, 5, 2], [48, 3, 2], [64, 3, 1], [16, 3, 1]]   # forest_cfc's
  dense_units: 128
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
  root: data_local/forest_pilot_intermediate_72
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
  every: 600
  episodes: 8
  # 5100..5107: disjoint from the recording seeds 3000..3191, the test / experiment
  # seeds 0..99, the canyon's validation 5000..5099 and the expert's tuning (>= 10000)
  first_seed: 5100
  env_id: guardian_policy/ForestTarget-v0
  env_kwargs: {resolution: [72, 128], control_rate: 10.0}
  observation_key: image
  # episode i takes entry i % 12 (the recording's schedule): every start point meets
  # every season; the 8 validation flights are the first 8 entries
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
output_dir: runs/pilot_imitation_forest
steps: 1200
batch_size: 16
seed: 0
log_every: 10
save_every: 300
keep_last: 20
num_threads: 1

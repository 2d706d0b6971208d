# The CanyonRun guardian f_G (CfC) and the paper's LSTM baseline: behaviour cloning on the
# expert's flights, then five DAgger rounds (guardian_policy/training/dagger.py). Round 5 ships
# as canyon_cfc / canyon_lstm.
#
#   guardian-policy record recipes/record_canyon_expert.yaml --workers=2
#   guardian-policy dagger recipes/dagger_canyon.yaml                            # CfC: rounds 0..5
#   guardian-policy dagger recipes/dagger_canyon.yaml --train.policy.head=lstm   # LSTM: rounds 0..5
#   python -m guardian_policy.training.export runs/guardian_canyon_cfc_m40_dagger5 canyon_cfc
#
# Round 0 trains runs/guardian_canyon_{head}_m40 on the expert's flights (3000 steps). Round k
# records data_local/canyon_dagger_m40_k (seeds 1200 + 100 (k - 1) .., 60 flights: the expert
# flies, the round k - 1 CfC takes the stick in bursts, the expert labels every frame), then
# trains runs/guardian_canyon_{head}_m40_dagger (k = 1) / _daggerk from round k - 1 on the
# expert's flights and recordings 1..k (2000 steps). The DAgger flights are the CfC's for both
# heads (learner), so the LSTM gets the same data and budget; run the CfC first, and the LSTM's
# recordings are found done. --rounds=N stops after round N; a killed run resumes.
name: guardian_canyon_{head}_m40
output_root: runs
recordings: data_local/canyon_dagger_m40
learner: guardian_canyon_cfc_m40
rounds: 5
first_seed: 1200          # CanyonRun's DAgger seeds are 1200..1999 (1900.. : learner-only probes)
seeds_per_round: 100
# what changes from a round on, as the shipped rounds had it
round_overrides:
  1: [--train.steps=2000]                 # the DAgger rounds' budget
  2: [--train.optim.ema_decay=0.998]      # from round 2: fly and save the weights' moving average
  3: [--record.workers=2]                 # rounds 3.. recorded with two workers (the same episodes, faster)
train:
  policy:
    preset: canyon
    image_shape: [3, 19, 33]
    head: cfc                 # lstm: the paper's baseline (cfc_* fields are unused by it)
    hidden_size: 32
    cfc_mode: default
    cfc_backbone_units: 64
    cfc_backbone_layers: 1
    fps: 20.0
    # the aircraft's instruments (air data and attitude), never its place in the canyon:
    # airspeed, roll, pitch, flight_path_angle, roll_rate, pitch_rate of the env state vector
    state_indices: [0, 2, 3, 6, 7, 8]
  data:
    root: data_local/canyon_expert_m40      # recipes/record_canyon_expert.yaml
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
    # the checkpoint of each round is picked by the reward on validation seeds 5000..5004,
    # disjoint from the test seeds 0..99
    every: 500
    episodes: 5
    first_seed: 5000
    env_id: guardian_policy/CanyonRun-v0
    env_kwargs: {mode: regular, aircraft: f16, control_rate: 20.0}
    metric: reward
    val_batches: 20
  steps: 3000                 # round 0 (~100 windows/s with 1 thread on this 2-core CPU)
  batch_size: 32
  seed: 0
  log_every: 20
  save_every: 250
  num_threads: 1
record:
  # as recipes/record_canyon_dagger.yaml (one round's recording on its own); seed, folder and
  # learner are set by each round
  env:
    id: guardian_policy/CanyonRun-v0
    kwargs:
      mode: regular
      aircraft: f16
      control_rate: 20.0
    image_key: raycast
    state_key: state
    state_names: [airspeed, height, roll, pitch, heading_error, lateral_offset,
                  flight_path_angle, roll_rate, pitch_rate]
    fps: 20
  pilot:
    name: expert
    # the labelling expert keeps 40 m from obstacles where the passage allows, as the
    # demonstrator of recipes/record_canyon_expert.yaml does (hub_card.md)
    kwargs: {preferred_clearance: 40.0}
  dataset:
    robot_type: f16
    float_copy: true
  augment:
    enabled: true
    mode: policy
    policy: "{learner}"       # each round puts its learner here: round k - 1 of `learner`
    start_probability: 0.03   # a burst about every 1.7 s of expert flight
    warmup_steps: 20
    min_steps: 10
    max_steps: 60
  episodes: 60
  workers: 1

# DAgger (Ross et al. 2011) for the guardian: the policy being trained flies, the expert labels.
# One recording on its own; `guardian-policy dagger recipes/dagger_canyon.yaml` records every
# round with this recipe's settings (its `record:` section) and trains after each.
#
#   guardian-policy record recipes/record_canyon_dagger.yaml \
#       --augment.policy=runs/guardian_canyon_cfc_m40 --dataset.root=data_local/canyon_dagger_m40_1
#
# Plain behaviour cloning on recipes/record_canyon_expert.yaml learns the expert's actions on
# the expert's own states; flown alone, the clone drifts into states it never saw and crashes
# (see hub_card.md). Here the expert flies, but in bursts of 0.5-3 s the learner takes the
# stick (augment.mode=policy) while the expert's action on every frame stays the label, so
# the dataset holds the expert's answer on the learner's own mistakes. Crashes end episodes
# early; those frames lead up to the learner's failures, which is what it needs to see.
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
  # The labelling expert keeps 40 m from obstacles where the passage allows (CanyonExpert's
  # preferred_clearance; default 22 m, hard minimum 13 m unchanged): its clone steers later
  # and less than it does, and the wider margin leaves the clone that room (hub_card.md).
  kwargs: {preferred_clearance: 40.0}
dataset:
  root: data_local/canyon_dagger_m40_1
  repo_id: local/canyon_dagger_m40_1
  robot_type: f16
  float_copy: true
augment:
  enabled: true
  mode: policy
  policy: runs/guardian_canyon_cfc_m40  # round 0 of recipes/dagger_canyon.yaml: its best checkpoint
  start_probability: 0.03               # a burst about every 1.7 s of expert flight
  warmup_steps: 20
  min_steps: 10
  max_steps: 60
episodes: 60
seed: 1200                # round r uses seeds 1200 + 100 (r - 1) ..: disjoint from every other use
workers: 1

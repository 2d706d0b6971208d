# The guardian's training data: about two hours of the scripted expert flying CanyonRun,
# as in the paper (88 episodes x ~82 s; an F-16 episode is 9 km at 110 m/s, 20 Hz).
#
#   guardian-policy record recipes/record_canyon_expert.yaml --workers=2
#
# Episode i is reset with seed `seed + i` (canyon, expert, perturbations), so any episode
# can be regenerated; meta/guardian_episodes.jsonl lists them.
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
  # The demonstrator keeps 40 m from obstacles where the passage allows (CanyonExpert's
  # preferred_clearance; default 22 m, hard minimum 13 m unchanged): its clone steers later
  # and less than it does, and the wider margin leaves the clone that room (hub_card.md).
  kwargs: {preferred_clearance: 40.0}
dataset:
  root: data_local/canyon_expert_m40
  repo_id: local/canyon_expert_m40
  robot_type: f16
  float_copy: true        # 8-bit depth resolves 3.1 m of 800 m range; keep the float32 copy
augment:
  # Closed-loop augmentation: about every 5 s the stick is held at a random deflection
  # (up to 0.3: ~55 deg/s roll rate, 4.5 deg/s flight-path rate) for 0.15-0.4 s while
  # the expert's corrective action stays the label (DAgger-style); ~6% of the frames.
  # 0.6 for up to 0.6 s doubled the expert's crash rate on seeds 1000-1007 (4/8 vs 1/8
  # unperturbed, 2/8 with these settings).
  enabled: true
  mode: action
  start_probability: 0.01
  warmup_steps: 40
  min_steps: 3
  max_steps: 8
  magnitude: 0.3
episodes: 88
seed: 1000                # seeds 1000..1087: disjoint from the expert's tuning (>= 10000) and evaluation (0..99) seeds
workers: 1

# The paper's real-drone protocol (Yin et al., "Human-in-the-loop results on a real drone":
# six people x 16 flights from four start points to a red camping chair, 8 alone and 8 with
# the guardian; max(d) and max(v)) in simulation, on ForestTarget, with the baselines it did
# not run.
#
#   guardian-policy experiment recipes/experiment_forest.yaml --out outputs/forest --workers 2
#
# Flights: the six simulated pilot profiles x 34 rounds per condition on the held-out test
# seeds 0..33 (the same forests, start points, seasons and pilot noise in every condition:
# paired flights; 8 pilot_alone + 8 attention_gated_gaze = the paper's 16 per person). On
# ForestTarget a simulated pilot's intention is ForestTeleoperator's (the EnvSpec's
# human_intent): a cruise speed chosen per flight with the spread of the paper's people
# flying alone (max(v) 1.56 +- 0.52 m/s), slowing near trunks by the steering law, and
# corrections in discrete moves of 0.2-0.5 s (sources in
# guardian_policy/envs/forest/teleoperator.py); the profile's delay, gain, motor noise,
# distraction and gaze act on it as on every env. Seed
# k starts at start point k % 4 in season (k + k // 4) % 3 (guardian_policy.experiment.envs
# .forest_reset_options): in each block of 12 seeds every (start, season) pair once. The
# paper's table is the first 8 rounds (paper_protocol: each start twice, the seasons 3/2/3).
# Full-length flights (max_time 60 s). The camera is 72x128, forest_cfc's
# (recipes/guardian_forest_cfc.yaml says why).
#
# Power (guardian_policy.experiment.stats: cohens_d, mann_whitney_power, mann_whitney_n; the
# run's p-values are Mann-Whitney's against pilot_alone). The paper's field effects are
# d = 0.29 for max(d) (1.03 +- 0.55 -> 0.86 +- 0.62 m) and d = 0.90 for max(v) (1.56 +- 0.52
# -> 1.10 +- 0.50 m/s). With 6 profiles, 8 rounds give 48 flights per condition: power 0.98
# for an effect of max(v)'s size and 0.28 for one of max(d)'s. 80% power for max(d) needs 199
# flights per condition: rounds 34 (204 flights; a run can be split by seed range and
# joined with experiment-merge, README):
#   python -c "from guardian_policy.experiment.stats import *; d = cohens_d(1.03, .55, .86, .62); print(d, mann_whitney_n(d), mann_whitney_power(48, d))"
#
# Conditions: pilot_alone and attention_gated_gaze (the paper's), guardian_alone (f_G flies,
# no pilot), linear_blend (a fixed 50/50 mix), risk_filter (the guardian flies while the time
# to collision with the nearest trees, from the env's obstacle list, is under the threshold:
# ObstacleTimeToCollisionGate; ForestTarget has no depth image for the canyon's ray-image
# TimeToCollisionGate), random_gating (interventions at random at the gaze switch's rate),
# gaze_presence_gating and gaze_distance_only (the gaze switch with only one of its two
# triggers: gaze missing beyond max_stale_s, or the distance of the attention centers).
# attention_gated_saliency: the same switch on the VisualBackProp center of the forest's
# pilot-imitation network f_R (forest_pilot_intermediate, recipes/pilot_imitation_forest.yaml),
# the paper's first field test.
#
# Cooperative QP: the model-free one, as in the canyon (default_qp on the action box). The
# quadrotor model (coop.linear_models.quadrotor_velocity_model) would only matter with
# output constraints y in S, and the forest's free space (around ~600 trunks) is no convex
# set; model-free, the QP is the closed form u = (Q_h u_R + I Q_G u_G) / (Q_h + I Q_G) on
# the action box, so the guardian share I Q_G / (Q_h + I Q_G) is exact, and no identified
# model's error enters the comparison.
#
# Gating values: d_f, d_f_saliency, ttc_threshold_s and blend_alpha were chosen on the
# forest's tuning seeds 6000..6003 (the seeds table of guardian_policy.training.config; the
# four start points once each, 24 flights a value) by
#   guardian-policy experiment recipes/experiment_forest.yaml --tune_only=true \
#       --gating.d_f=null --gating.d_f_saliency=null --gating.ttc_threshold_s=null \
#       --gating.blend_alpha=null --gating.random_mean_duration_s=null --out=outputs/forest_tune --workers=2
# (17 min on 2 cores), which wrote docs/experiment_forest_tuning.json (objective: risk + 0.5 x
# guardian share, as the canyon's); random_gating's per-profile rates and mean spell are the
# gaze switch's at the chosen d_f on those flights. On 24 flights a crash is 0.042 of risk,
# so three of the choices sit at their grid's low-intervention end (ttc 0.5 s, blend 0.25,
# d_f_saliency 0.3): there the risk differences between values are one or two crashes, and
# the cost of intervening decides. ttc_threshold_s is the risk filter's time to collision
# with the nearest trees (ForestTarget has no depth image for the canyon's ray-image gate).
# The hysteresis and dwell and the QP weights are the canyon's.
# Cost, measured on this 2-core machine (an AMD EPYC): 59 min for the 1,666 flights (8
# conditions x 6 profiles x 34 + 34 guardian alone, ~2 s of wall time per flight with 2
# workers, a third of it beside a test suite), 17 min for the tuning's 552 flights.
env_id: guardian_policy/ForestTarget-v0
env_kwargs: {resolution: [72, 128], control_rate: 10.0, max_time: 60.0}
guardian: forest_cfc
guardian_lstm: null
pilot_model: forest_pilot_intermediate
profiles: [novice_overloaded, novice, intermediate_busy, intermediate, proficient, veteran]
conditions: [pilot_alone, guardian_alone, attention_gated_gaze, attention_gated_saliency,
             linear_blend, risk_filter, random_gating, gaze_presence_gating, gaze_distance_only]
first_seed: 0
rounds: 34
paper_rounds: 8
paper_first_seed: 0
gating:
  d_f: 0.4
  d_f_saliency: 0.3         # attention_gated_saliency only
  ttc_threshold_s: 0.5
  blend_alpha: 0.25
  random_rate: {novice_overloaded: 0.2338, novice: 0.1633, intermediate_busy: 0.1327, intermediate: 0.0588, proficient: 0.0369, veteran: 0.0368}
  random_mean_duration_s: 0.9747
  d_off_ratio: 0.8
  min_dwell_s: 0.5
  max_stale_s: 0.3
  guardian_weight: 50.0
  horizon: 10
tuning:
  first_seed: 6000
  rounds: 4
  d_f: [0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]
  d_f_saliency: [0.025, 0.05, 0.075, 0.1, 0.15, 0.2, 0.3]
  ttc_threshold_s: [0.5, 1.0, 1.5, 2.5, 3.5]
  blend_alpha: [0.25, 0.5, 0.75]
  intervention_cost: 0.5
sweep:
  # no d_f sweep by default (each d_f is 48 more flights); --sweep.rounds=8 adds one
  d_f: [0.15, 0.3, 0.5]
  rounds: 0
video:
  enabled: true
  profile: intermediate_busy
  condition: attention_gated_gaze
  seed: null
  path: flight.mp4
  chase_view: true
tuning_table: docs/experiment_forest_tuning.json
out: outputs/forest
workers: 2

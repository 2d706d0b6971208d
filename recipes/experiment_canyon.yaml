# The paper's simulation experiment (Yin et al., "Human-in-the-loop experiments"), and the
# baselines it did not run, on the shipped policies: the main job.
#
#   guardian-policy experiment recipes/experiment_canyon.yaml --out=outputs/experiment --workers=2
#
# Six simulated pilot profiles x 50 rounds per condition on the held-out seeds 0..49 (the same
# canyons and the same pilot noise in every condition: paired flights); the first 10 rounds are
# the paper's protocol (6 people x 10 rounds with and 10 without the guardian) and get their
# own table. Flights are 4.5 km (~41 s at the F-16's 110 m/s): a round of the paper's game,
# long enough that the pilots alone crash about as often as the paper's humans did (46%).
#
# The gating values below were chosen on the tuning seeds 3000..3004 by
#   guardian-policy experiment recipes/experiment_canyon.yaml --tune_only=true \
#       --gating.d_f=null --gating.d_f_saliency=null --gating.ttc_threshold_s=null \
#       --gating.blend_alpha=null --gating.random_mean_duration_s=null
# --out=outputs/tune --workers=2 (about 7 min on 2 cores), which wrote
# docs/experiment_canyon_tuning.json (objective: risk + 0.5 x guardian share, see
# ExperimentConfig.tuning); the main run copies that table into results.json / results.md.
#
# Two controls split the paper's switch into its triggers (guardian_policy.experiment.runner):
# gaze_presence_gating hands over only when the gaze is missing or off the image longer than
# gating.max_stale_s (the switch with d_f = inf), gaze_distance_only only when the attention
# centers are farther apart than d_f (stale gaze holds the last decision). Both are tested
# against pilot_alone and against attention_gated_gaze (results.json "tests_vs_gaze").
env_id: guardian_policy/CanyonRun-v0
env_kwargs: {mode: regular, aircraft: f16, control_rate: 20.0, flight_distance: 4500.0}
guardian: canyon_cfc
guardian_lstm: canyon_lstm
pilot_model: canyon_pilot_intermediate
profiles: [novice_overloaded, novice, intermediate_busy, intermediate, proficient, veteran]
conditions: [pilot_alone, guardian_alone, attention_gated_gaze, attention_gated_saliency,
             linear_blend, risk_filter, random_gating, gaze_presence_gating, gaze_distance_only]
first_seed: 0
rounds: 50
paper_rounds: 10
gating:
  d_f: 0.4
  d_f_saliency: 0.05
  ttc_threshold_s: 3.5
  blend_alpha: 0.5
  random_rate: {novice_overloaded: 0.1790, novice: 0.1252, intermediate_busy: 0.1113, intermediate: 0.0495, proficient: 0.0409, veteran: 0.0195}
  random_mean_duration_s: 1.0473
  d_off_ratio: 0.8
  min_dwell_s: 0.5
  max_stale_s: 0.3
  guardian_weight: 50.0
  horizon: 10
tuning:
  first_seed: 3000
  rounds: 5
  # each grid reaches past the values chosen, so that no choice sits on an edge
  d_f: [0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]
  # f_R's saliency center is tuned on its own grid: it chooses lower thresholds than gaze does
  d_f_saliency: [0.025, 0.05, 0.075, 0.1, 0.15, 0.2, 0.3]
  ttc_threshold_s: [1.0, 1.5, 2.5, 3.5, 5.0]
  blend_alpha: [0.25, 0.5, 0.75]
  intervention_cost: 0.5
sweep:
  d_f: [0.05, 0.1, 0.15, 0.2, 0.3, 0.5]
  rounds: 5
analysis:
  seeds: [0, 1]
  every: 5
  max_waypoint_px: 60
  radius_px: 3.0
  noise_std: 0.05
  noise_draws: 4
  examples: 4
video:
  enabled: true
  profile: intermediate_busy
  condition: attention_gated_gaze
  seed: null
  path: flight.mp4
  chase_view: true
tuning_table: docs/experiment_canyon_tuning.json
out: outputs/experiment
workers: 2

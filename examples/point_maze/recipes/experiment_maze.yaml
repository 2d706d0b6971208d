# The shared-autonomy experiment on PointMazeCamera, through the package's own runner: the
# peers' pilots (Yoneda et al. 2023: noisy eps 0.3, laggy p 0.85, no eyes) and the package's
# `veteran` simulated human pilot (reaction delay, lapses, a gaze model on the goal / the
# route's next corner / the ball; the profile f_R imitates), alone and with the guardian, on
# seeds 0..99 (the same goals, starts and pilot noise in every condition: paired episodes).
#
#   export GUARDIAN_POLICY_ENV_MODULES=point_maze_camera PYTHONPATH=examples/point_maze
#   guardian-policy experiment examples/point_maze/recipes/experiment_maze.yaml
#
# The gating values below were chosen on the tuning seeds 24000..24019 (no recording,
# validation or evaluation uses them) by
#   guardian-policy experiment examples/point_maze/recipes/experiment_maze.yaml \
#       --tune_only=true --gating.d_f=null --gating.d_f_saliency=null \
#       --gating.blend_alpha=null --gating.random_mean_duration_s=null \
#       --out=outputs/tune_maze
# which wrote examples/point_maze/recipes/experiment_maze_tuning.json (objective: crash
# rate + 0.5 x guardian share, ExperimentConfig.tuning).
#
# The peers' pilots have no eyes (their gaze is never valid), so attention_gated_gaze hands
# them over to the guardian from the first step (the switch's stale-gaze rule); their
# attention-gated condition is attention_gated_saliency, where f_R's VisualBackProp map
# stands in for the pilot's attention. The maze has no time-to-collision source, so the
# risk filter is not flown.
env_id: point_maze_camera:point_maze_example/PointMazeCamera-v0
env_kwargs: {}
guardian: examples/point_maze/guardian_maze_cfc
guardian_lstm: null
pilot_model: examples/point_maze/maze_pilot_veteran
profiles: [peer_noisy, peer_laggy, veteran]
# the canyon's conditions but the risk filter (no time-to-collision source here):
# gaze_presence_gating and gaze_distance_only split the gaze switch into its two triggers
conditions: [pilot_alone, guardian_alone, attention_gated_gaze, attention_gated_saliency,
             linear_blend, random_gating, gaze_presence_gating, gaze_distance_only]
first_seed: 0
rounds: 100
paper_rounds: 100
gating:
  d_f: 0.15
  d_f_saliency: 0.025
  ttc_threshold_s: 3.5        # unused: no risk filter
  blend_alpha: 0.5
  random_rate: {peer_noisy: 0.8758, peer_laggy: 0.8244, veteran: 0.5159}
  random_mean_duration_s: 1.3875
  d_off_ratio: 0.8
  min_dwell_s: 0.5
  max_stale_s: 0.3
  guardian_weight: 50.0
  horizon: 10
tuning:
  first_seed: 24000
  rounds: 20
  # each grid reaches past the values chosen, so that no choice sits on an edge
  d_f: [0.025, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5]
  d_f_saliency: [0.0125, 0.025, 0.05, 0.075, 0.1, 0.15, 0.2, 0.3]
  ttc_threshold_s: [3.5]
  blend_alpha: [0.25, 0.5, 0.75]
  intervention_cost: 0.5
sweep:
  d_f: [0.05, 0.1, 0.2, 0.3, 0.5]
  rounds: 10
video:
  enabled: false
tuning_table: examples/point_maze/recipes/experiment_maze_tuning.json
out: outputs/experiment_maze
workers: 2

# The online calibration of rkmpc's tube on the quadrotor waypoint task, on the shipped
# data seeds 0..9 (those of quadrotor_waypoint_more_data, where the change was measured
# first) and on seeds 200..209 (used once before, by nominal-kmpc in
# quadrotor_unseen_seeds; never by rkmpc).
# Everything as quadrotor_waypoint_more_data.yaml (one 300-step pid-hover trajectory,
# noise 0.1, d_x = d_u = 2, T = 15, 200 steps).
#
#   rkmpc                 the default: aci_gamma auto (alpha / (1 - alpha)), widen only,
#                         the quantile tracker beyond the largest score (aci_tracking 0.1)
#   rkmpc-aci-narrowing   the same with aci_narrowing: true (ACI as published: the level
#                         may rise above alpha and narrow the tube below the offline quantile)
#   rkmpc-aci-before      the online calibration before this version: aci_gamma 0.005, the
#                         level free to rise, the threshold stuck at the largest score
#   rkmpc-all-segments    the calibration before this version: every held-out segment, however
#                         short, calibrates (conformal_calibration: all)
#
#   rkmpc-bench run conformal_variants_quadrotor -o results/conformal_variants/quadrotor
name: conformal_variants_quadrotor
env: {id: rkmpc_bench/Quadrotor-v0}
episode_steps: 200
reach_tol: 0.3
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 200, 201, 202, 203, 204, 205, 206, 207, 208, 209]
plan_steps: [0]
data:
  trajectories: 1
  steps: 300
  policy: {controller: pid-hover, noise: 0.1}
controller_defaults:
  d_x: 2
  d_u: 2
  horizon: 15
  Q: [1.0, 1.0, 1.0, 10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1]
  R: 0.1
  relative: [x, y, z]
  ridge: auto
  solver: {name: CLARABEL, options: {max_iter: 50}}
scenarios:
  - name: waypoint
    initial_state: [0.0, 0.0, 60.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    target: [5.0, 5.0, 70.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
controllers:
  - {name: rkmpc}
  - {name: rkmpc, label: rkmpc-aci-narrowing, params: {aci_narrowing: true}}
  - {name: rkmpc, label: rkmpc-aci-before, params: {aci_gamma: 0.005, aci_tracking: 0.0, aci_narrowing: true}}
  - {name: rkmpc, label: rkmpc-all-segments, params: {conformal_calibration: all}}

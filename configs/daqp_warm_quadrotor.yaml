# rkmpc's DAQP models kept and warm-started (qp_solver reuse: true, the bench's rkmpc-warm)
# against the default, on the quadrotor waypoint task of quadrotor_waypoint_more_data.yaml
# (everything as there), on its seeds 0..9 and on seeds 200..209 (those of
# conformal_variants_quadrotor.yaml). The robust QP has 1,650 rows here, so a solve
# from the last working set instead of an empty one is where warm starts pay
# (README, solve times).
#
#   rkmpc-bench run daqp_warm_quadrotor -o results/daqp_warm/quadrotor
name: daqp_warm_quadrotor
env: {id: rkmpc_bench/Quadrotor-v0}
episode_steps: 200
reach_tol: 0.3
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 200, 201, 202, 203, 204, 205, 206, 207, 208, 209]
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
  - {name: rkmpc, label: rkmpc-warm, params: {qp_solver: {name: DAQP, reuse: true}}}

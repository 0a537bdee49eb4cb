# configs/recovery.yaml's four variants of what rkmpc does when no tube can hold, on
# the quadrotor waypoint task without a speed limit (configs/quadrotor_waypoint_more_data.yaml's
# task, data and seeds): what the variants cost where the bounds never bind.
#   rkmpc-bench run recovery_quadrotor_waypoint -o results/recovery/quadrotor_waypoint
name: recovery_quadrotor_waypoint
env: {id: rkmpc_bench/Quadrotor-v0}
episode_steps: 200
reach_tol: 0.3
seeds: {range: [0, 10]}
data:
  trajectories: 1
  steps: 300
  policy: {controller: pid-hover, noise: 0.1}
controller_defaults:
  nominal_test_steps: 1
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
  - {name: rkmpc, label: rkmpc-test-1}
  - {name: rkmpc, label: rkmpc-test-3, params: {nominal_test_steps: 3}}
  - {name: rkmpc, label: rkmpc-test-5, params: {nominal_test_steps: 5}}
  - {name: rkmpc, label: rkmpc-longest, params: {prefix_search: longest}}
  - {name: rkmpc, label: rkmpc-elastic, params: {fallback_layers: [tube-prefix, elastic-tube, shifted-tube, soft]}}
  - {name: rkmpc, label: rkmpc-longest-elastic,
     params: {prefix_search: longest, fallback_layers: [tube-prefix, elastic-tube, shifted-tube, soft]}}

# configs/recovery_quadrotor.yaml's candidates on data seeds 100..109 (unseen): the
# quadrotor under its speed limit.
#   rkmpc-bench run recovery_quadrotor_unseen -o results/recovery/quadrotor_speed_limit_unseen
name: recovery_quadrotor_unseen
env: {id: rkmpc_bench/Quadrotor-v0, kwargs: {speed_limit: [0.5, 0.5, 1.0]}}
episode_steps: 300
reach_tol: 0.3
seeds: {range: [100, 110]}
data:
  trajectories: 1
  steps: 400
  policy: {controller: pid-hover, params: {max_speed_xy: 0.6, max_speed_z: 0.8}, noise: 0.1}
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
  - {name: rkmpc, label: rkmpc-longest-elastic,
     params: {prefix_search: longest, fallback_layers: [tube-prefix, elastic-tube, shifted-tube, soft]}}

# nominal_test_steps: auto (controllers/rkmpc.py, response_delays): the untightened plan
# passes the tube-prefix layer's test only if each constraint row keeps its tube over
# that row's response delay under the model, the first step at which the inputs' effect
# on the row reaches 10% of its largest (a declared constant), the default since it was
# measured here. `rkmpc` (auto) beside rkmpc-test-1 (the one-step test, the default before), on
# configs/recovery_quadrotor.yaml's task, data and seeds.
# rkmpc-auto-elastic: the default test with the elastic-tube layer in place of nominal
# (measured after the default changed; a candidate, not the default).
#   rkmpc-bench run recovery_auto_quadrotor -o results/recovery/auto/quadrotor_speed_limit
name: recovery_auto_quadrotor
env: {id: rkmpc_bench/Quadrotor-v0, kwargs: {speed_limit: [0.5, 0.5, 1.0]}}
episode_steps: 300
reach_tol: 0.3
seeds: {range: [0, 10]}
data:
  trajectories: 1
  steps: 400
  policy: {controller: pid-hover, params: {max_speed_xy: 0.6, max_speed_z: 0.8}, noise: 0.1}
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
  - {name: rkmpc, label: rkmpc-test-1, params: {nominal_test_steps: 1}}
  - {name: rkmpc}
  - {name: rkmpc, label: rkmpc-auto-elastic, params: {fallback_layers: [tube-prefix, elastic-tube, shifted-tube, soft]}}

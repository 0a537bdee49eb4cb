# nominal_test_steps: auto (controllers/rkmpc.py, response_delays): the untightened plan
# passes the tube-prefix layer's test only if each constraint row keeps its tube over
# that row's response delay under the model, the first step at which the inputs' effect
# on the row reaches 10% of its largest (a declared constant), the default since it was
# measured here. `rkmpc` (auto) beside rkmpc-test-1 (the one-step test, the default before), on
# configs/recovery_vanderpol.yaml's task, data and seeds.
# rkmpc-auto-elastic: the default test with the elastic-tube layer in place of nominal
# (measured after the default changed; a candidate, not the default).
#   rkmpc-bench run recovery_auto_vanderpol -o results/recovery/auto/vanderpol
name: recovery_auto_vanderpol
env:
  id: rkmpc_bench/VanDerPol-v0
  kwargs: {dt: 0.05, substeps: 5}
episode_steps: 80
reach_tol: 0.05
seeds: {range: [0, 20]}
data: {trajectories: 10, steps: 20}
controller_defaults: {d_x: 3, d_u: 3, horizon: 20, Q: [1.0, 1.0], R: 0.01}
scenarios:
  - {name: regulate, initial_state: [0.9, 0.0], target: [0.0, 0.0]}
  - {name: setpoint, initial_state: [-0.5, 0.0], target: [0.5, 0.0]}
controllers:
  - {name: rkmpc, label: rkmpc-test-1, params: {nominal_test_steps: 1}}
  - {name: rkmpc}
  - {name: rkmpc, label: rkmpc-auto-elastic, params: {fallback_layers: [tube-prefix, elastic-tube, shifted-tube, soft]}}

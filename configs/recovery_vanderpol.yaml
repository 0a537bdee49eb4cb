# configs/recovery.yaml's four variants of what rkmpc does when no tube can hold, on
# configs/vanderpol.yaml's scenarios, data and seeds.
#   rkmpc-bench run recovery_vanderpol -o results/recovery/vanderpol
name: recovery_vanderpol
env:
  id: rkmpc_bench/VanDerPol-v0
  kwargs: {dt: 0.05, substeps: 5}
episode_steps: 80
reach_tol: 0.05
seeds: {range: [0, 20]}
data: {trajectories: 10, steps: 20}
controller_defaults: {d_x: 3, d_u: 3, horizon: 20, Q: [1.0, 1.0], R: 0.01, nominal_test_steps: 1}
scenarios:
  - {name: regulate, initial_state: [0.9, 0.0], target: [0.0, 0.0]}
  - {name: setpoint, initial_state: [-0.5, 0.0], target: [0.5, 0.0]}
controllers:
  - {name: rkmpc, label: rkmpc-test-1}
  - {name: rkmpc, label: rkmpc-test-3, params: {nominal_test_steps: 3}}
  - {name: rkmpc, label: rkmpc-test-5, params: {nominal_test_steps: 5}}
  - {name: rkmpc, label: rkmpc-longest, params: {prefix_search: longest}}
  - {name: rkmpc, label: rkmpc-elastic, params: {fallback_layers: [tube-prefix, elastic-tube, shifted-tube, soft]}}
  - {name: rkmpc, label: rkmpc-longest-elastic,
     params: {prefix_search: longest, fallback_layers: [tube-prefix, elastic-tube, shifted-tube, soft]}}

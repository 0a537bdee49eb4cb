# nominal_test_steps: auto (controllers/rkmpc.py, response_delays): the untightened plan
# passes the tube-prefix layer's test only if each constraint row keeps its tube over
# that row's response delay under the model, the first step at which the inputs' effect
# on the row reaches 10% of its largest (a declared constant), the default since it was
# measured here. `rkmpc` (auto) beside rkmpc-test-1 (the one-step test, the default before), on
# configs/recovery.yaml's task, data and seeds.
# rkmpc-auto-elastic: the default test with the elastic-tube layer in place of nominal
# (measured after the default changed; a candidate, not the default).
#   rkmpc-bench run recovery_auto -o results/recovery/auto/duffing
name: recovery_auto
env: {id: rkmpc_bench/Duffing-v0}
episode_steps: 80
reach_tol: 0.05
margin_tol: 0.05
seeds: {range: [0, 20]}
data: {trajectories: 5, steps: 6}
controller_defaults: {d_x: 3, d_u: 3, horizon: 10, Q: [1.0, 1.0], R: 0.01}
scenarios:
  - {name: case1, initial_state: [0.5, 0.0], target: [-1.25, 0.0]}     # configs/duffing_paper.yaml
  - {name: case2, initial_state: [-0.5, -2.0], target: [0.0, 0.0]}
  - {name: momentum_up, initial_state: [-0.5, 0.7], target: [0.6, 0.0]}
  - {name: plunge, initial_state: [-2.2, -1.8], target: [-1.5, 0.0]}
  - {name: target_near, initial_state: [-1.0, 0.0], target: [0.7, 0.0]}
  - {name: weak_actuator, initial_state: [-0.5, -2.0], target: [0.0, 0.0], env_kwargs: {max_force: 2.0}}
  - {name: tight_box, initial_state: [0.0, 0.0], target: [-1.0, 0.0],
     env_kwargs: {state_lower: [-3.0, -0.4], state_upper: [0.75, 0.4]}}
  - random: {count: 5, seed: 2026, prefix: random, initial_lower: [-1.8, -1.0], initial_upper: [0.5, 0.6],
             target_lower: [-1.5, 0.0], target_upper: [0.5, 0.0]}
controllers:
  - {name: rkmpc, label: rkmpc-test-1, params: {nominal_test_steps: 1}}
  - {name: rkmpc}
  - {name: rkmpc, label: rkmpc-auto-elastic, params: {fallback_layers: [tube-prefix, elastic-tube, shifted-tube, soft]}}

# What rkmpc does when no tube can hold (controllers/rkmpc.py, item 7): the
# default of its time beside the changes measured for the quadrotor's speed limit
# (configs/quadrotor_speed_limit.yaml), where that default rode the limit on its
# untightened plans and violated in 10 of 10 runs. Every controller here pins
# nominal_test_steps: 1 (controller_defaults), the default until the version that
# made it "auto" (configs/recovery_auto*.yaml compare the two):
#
#   rkmpc-test-1             the default of its time: fallback layers tube-prefix,
#                            nominal, shifted-tube, soft; the tube-prefix layer passes
#                            the untightened plan on when its next state keeps the
#                            one-step tube (prefix_search: nominal-first,
#                            nominal_test_steps: 1), else the longest feasible prefix
#   rkmpc-test-3, -5         the untightened plan passes only if its first 3 (5)
#                            states keep the tube (nominal_test_steps: 3, 5)
#   rkmpc-longest            the longest feasible prefix of the tube always
#                            (prefix_search: longest)
#   rkmpc-elastic            elastic-tube instead of nominal after the prefix: when no
#                            prefix of the tube is feasible, the plan that violates
#                            the tube least (exact L1 penalty at every step), the
#                            untightened constraints hard
#   rkmpc-longest-elastic    both of the last two
#
# Everything else is the shipped configs' (configs/duffing_paper.yaml's two cases and
# configs/duffing_stress.yaml): same data, seeds, scenarios.
#   rkmpc-bench run recovery -o results/recovery/duffing
name: recovery
env: {id: rkmpc_bench/Duffing-v0}
episode_steps: 80
reach_tol: 0.05
margin_tol: 0.05
seeds: {range: [0, 20]}
data: {trajectories: 5, steps: 6}
controller_defaults: {d_x: 3, d_u: 3, horizon: 10, Q: [1.0, 1.0], R: 0.01, nominal_test_steps: 1}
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
  - {name: rkmpc, label: rkmpc-test-1}
  - {name: rkmpc, label: rkmpc-test-3, params: {nominal_test_steps: 3}}
  - {name: rkmpc, label: rkmpc-test-5, params: {nominal_test_steps: 5}}
  - {name: rkmpc, label: rkmpc-longest, params: {prefix_search: longest}}
  - {name: rkmpc, label: rkmpc-elastic, params: {fallback_layers: [tube-prefix, elastic-tube, shifted-tube, soft]}}
  - {name: rkmpc, label: rkmpc-longest-elastic,
     params: {prefix_search: longest, fallback_layers: [tube-prefix, elastic-tube, shifted-tube, soft]}}

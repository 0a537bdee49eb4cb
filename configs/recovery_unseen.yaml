# configs/recovery.yaml's candidates (the default and the longer tests of the
# untightened plan) on data seeds 100..119, never used by the shipped configs
# (whose seeds are 0..19): the Duffing scenarios of configs/conformal_variants.yaml.
#   rkmpc-bench run recovery_unseen -o results/recovery/duffing_unseen
name: recovery_unseen
env: {id: rkmpc_bench/Duffing-v0}
episode_steps: 80
reach_tol: 0.05
margin_tol: 0.05
seeds: {range: [100, 120]}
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

name: recovery_quadrotor_waypoint
env:
  id: rkmpc_bench/Quadrotor-v0
  kwargs: {}
scenarios:
- name: waypoint
  initial_state:
  - 0.0
  - 0.0
  - 60.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  target:
  - 5.0
  - 5.0
  - 70.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  env_kwargs: {}
controllers:
- name: rkmpc
  label: rkmpc-test-1
  params: {}
  defaults:
    nominal_test_steps: 1
    d_x: 2
    d_u: 2
    horizon: 15
    Q:
    - 1.0
    - 1.0
    - 1.0
    - 10.0
    - 10.0
    - 10.0
    - 1.0
    - 1.0
    - 1.0
    - 0.1
    - 0.1
    - 0.1
    R: 0.1
    relative:
    - x
    - y
    - z
    ridge: auto
    solver:
      name: CLARABEL
      options:
        max_iter: 50
- name: rkmpc
  label: rkmpc-test-3
  params:
    nominal_test_steps: 3
  defaults:
    nominal_test_steps: 1
    d_x: 2
    d_u: 2
    horizon: 15
    Q:
    - 1.0
    - 1.0
    - 1.0
    - 10.0
    - 10.0
    - 10.0
    - 1.0
    - 1.0
    - 1.0
    - 0.1
    - 0.1
    - 0.1
    R: 0.1
    relative:
    - x
    - y
    - z
    ridge: auto
    solver:
      name: CLARABEL
      options:
        max_iter: 50
- name: rkmpc
  label: rkmpc-test-5
  params:
    nominal_test_steps: 5
  defaults:
    nominal_test_steps: 1
    d_x: 2
    d_u: 2
    horizon: 15
    Q:
    - 1.0
    - 1.0
    - 1.0
    - 10.0
    - 10.0
    - 10.0
    - 1.0
    - 1.0
    - 1.0
    - 0.1
    - 0.1
    - 0.1
    R: 0.1
    relative:
    - x
    - y
    - z
    ridge: auto
    solver:
      name: CLARABEL
      options:
        max_iter: 50
- name: rkmpc
  label: rkmpc-longest
  params:
    prefix_search: longest
  defaults:
    nominal_test_steps: 1
    d_x: 2
    d_u: 2
    horizon: 15
    Q:
    - 1.0
    - 1.0
    - 1.0
    - 10.0
    - 10.0
    - 10.0
    - 1.0
    - 1.0
    - 1.0
    - 0.1
    - 0.1
    - 0.1
    R: 0.1
    relative:
    - x
    - y
    - z
    ridge: auto
    solver:
      name: CLARABEL
      options:
        max_iter: 50
- name: rkmpc
  label: rkmpc-elastic
  params:
    fallback_layers:
    - tube-prefix
    - elastic-tube
    - shifted-tube
    - soft
  defaults:
    nominal_test_steps: 1
    d_x: 2
    d_u: 2
    horizon: 15
    Q:
    - 1.0
    - 1.0
    - 1.0
    - 10.0
    - 10.0
    - 10.0
    - 1.0
    - 1.0
    - 1.0
    - 0.1
    - 0.1
    - 0.1
    R: 0.1
    relative:
    - x
    - y
    - z
    ridge: auto
    solver:
      name: CLARABEL
      options:
        max_iter: 50
- name: rkmpc
  label: rkmpc-longest-elastic
  params:
    prefix_search: longest
    fallback_layers:
    - tube-prefix
    - elastic-tube
    - shifted-tube
    - soft
  defaults:
    nominal_test_steps: 1
    d_x: 2
    d_u: 2
    horizon: 15
    Q:
    - 1.0
    - 1.0
    - 1.0
    - 10.0
    - 10.0
    - 10.0
    - 1.0
    - 1.0
    - 1.0
    - 0.1
    - 0.1
    - 0.1
    R: 0.1
    relative:
    - x
    - y
    - z
    ridge: auto
    solver:
      name: CLARABEL
      options:
        max_iter: 50
data:
  trajectories: 1
  steps: 300
  action_scale: 1.0
  policy:
    controller: pid-hover
    noise: 0.1
episode_steps: 200
seeds:
- 0
- 1
- 2
- 3
- 4
- 5
- 6
- 7
- 8
- 9
reach_tol: 0.3
violation_tol: 1.0e-06
margin_tol: 0.05
plan_steps:
- 0
- 10
output: null
cost:
  Q:
  - 1.0
  - 1.0
  - 1.0
  - 10.0
  - 10.0
  - 10.0
  - 1.0
  - 1.0
  - 1.0
  - 0.1
  - 0.1
  - 0.1
  R: 0.1
tube_check_every: 1
deadline_fraction: 0.1
description: ''
run:
  kind: run
  partial: false
  episodes: 60
  episodes_planned: 60

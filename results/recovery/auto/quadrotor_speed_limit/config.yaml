name: recovery_auto_quadrotor
env:
  id: rkmpc_bench/Quadrotor-v0
  kwargs:
    speed_limit:
    - 0.5
    - 0.5
    - 1.0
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
  params:
    nominal_test_steps: 1
  defaults:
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
  label: rkmpc
  params: {}
  defaults:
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
  label: rkmpc-auto-elastic
  params:
    fallback_layers:
    - tube-prefix
    - elastic-tube
    - shifted-tube
    - soft
  defaults:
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
  steps: 400
  action_scale: 1.0
  policy:
    controller: pid-hover
    params:
      max_speed_xy: 0.6
      max_speed_z: 0.8
    noise: 0.1
episode_steps: 300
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
  episodes: 30
  episodes_planned: 30

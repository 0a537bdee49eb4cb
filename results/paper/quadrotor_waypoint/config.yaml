name: quadrotor_waypoint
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
- name: nominal-kmpc
  label: nominal-kmpc
  params:
    ridge: 0.0
    history: zeros
    solver:
      name: ECOS
      options:
        max_iters: 50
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
- name: rkmpc-paper
  label: rkmpc-paper
  params:
    ridge: 0.0
    history: zeros
    solver:
      name: ECOS
      options:
        max_iters: 50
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
- name: rkmpc
  label: rkmpc
  params:
    relative:
    - x
    - y
    - z
    solver:
      options:
        max_iter: 50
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
- name: rkmpc
  label: rkmpc-lipschitz
  params:
    relative:
    - x
    - y
    - z
    tube: lipschitz
    solver:
      options:
        max_iter: 50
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
- name: pid-hover
  label: pid-hover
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
- name: oracle-nmpc
  label: oracle-nmpc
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
data:
  trajectories: 5
  steps: 10
  action_scale: 1.0
  policy: random
episode_steps: 200
seeds:
- 0
- 1
- 2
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
  episodes: 18
  episodes_planned: 18

name: qp_variants
env:
  id: rkmpc_bench/Duffing-v0
  kwargs: {}
scenarios:
- name: case1
  initial_state:
  - 0.5
  - 0.0
  target:
  - -1.25
  - 0.0
  env_kwargs: {}
- name: case2
  initial_state:
  - -0.5
  - -2.0
  target:
  - 0.0
  - 0.0
  env_kwargs: {}
controllers:
- name: rkmpc
  label: rkmpc-lipschitz
  params:
    tube: lipschitz
  defaults:
    d_x: 3
    d_u: 3
    horizon: 10
    Q:
    - 1.0
    - 1.0
    R: 0.01
- name: rkmpc-qp
  label: rkmpc-qp-linf-osqp
  params: {}
  defaults:
    d_x: 3
    d_u: 3
    horizon: 10
    Q:
    - 1.0
    - 1.0
    R: 0.01
- name: rkmpc-qp
  label: rkmpc-qp-linf-daqp
  params:
    solver: DAQP
    solver_options: {}
  defaults:
    d_x: 3
    d_u: 3
    horizon: 10
    Q:
    - 1.0
    - 1.0
    R: 0.01
- name: rkmpc-qp
  label: rkmpc-qp-l1-daqp
  params:
    solver: DAQP
    solver_options: {}
    norm: l1
  defaults:
    d_x: 3
    d_u: 3
    horizon: 10
    Q:
    - 1.0
    - 1.0
    R: 0.01
data:
  trajectories: 5
  steps: 6
  action_scale: 1.0
  policy: random
episode_steps: 80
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
- 10
- 11
- 12
- 13
- 14
- 15
- 16
- 17
- 18
- 19
reach_tol: 0.05
violation_tol: 1.0e-06
margin_tol: 0.05
plan_steps:
- 0
output: null
cost:
  Q:
  - 1.0
  - 1.0
  R: 0.01
tube_check_every: 1
deadline_fraction: 0.1
description: ''
run:
  kind: run
  partial: false
  episodes: 160
  episodes_planned: 160

name: lipschitz_ablations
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
- name: rkmpc
  label: soft-tube-first
  params:
    tube: lipschitz
    ridge: 0.01
    fallback_layers:
    - soft-tube
    - nominal
    - soft
  defaults:
    d_x: 3
    d_u: 3
    horizon: 10
    Q:
    - 1.0
    - 1.0
    R: 0.01
- name: rkmpc
  label: no-online
  params:
    tube: lipschitz
    online: none
  defaults:
    d_x: 3
    d_u: 3
    horizon: 10
    Q:
    - 1.0
    - 1.0
    R: 0.01
- name: rkmpc
  label: online-errors
  params:
    tube: lipschitz
    online: errors
  defaults:
    d_x: 3
    d_u: 3
    horizon: 10
    Q:
    - 1.0
    - 1.0
    R: 0.01
- name: rkmpc
  label: no-tube
  params:
    tube: lipschitz
    lipschitz: scaled
    lipschitz_factor: 1.0e-09
  defaults:
    d_x: 3
    d_u: 3
    horizon: 10
    Q:
    - 1.0
    - 1.0
    R: 0.01
- name: nominal-kmpc
  label: nominal-ridge-repeat
  params:
    ridge: 0.01
    history: repeat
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
  episodes: 72
  episodes_planned: 72

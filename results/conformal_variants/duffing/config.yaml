name: conformal_variants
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
- name: momentum_up
  initial_state:
  - -0.5
  - 0.7
  target:
  - 0.6
  - 0.0
  env_kwargs: {}
- name: plunge
  initial_state:
  - -2.2
  - -1.8
  target:
  - -1.5
  - 0.0
  env_kwargs: {}
- name: target_near
  initial_state:
  - -1.0
  - 0.0
  target:
  - 0.7
  - 0.0
  env_kwargs: {}
- name: weak_actuator
  initial_state:
  - -0.5
  - -2.0
  target:
  - 0.0
  - 0.0
  env_kwargs:
    max_force: 2.0
- name: tight_box
  initial_state:
  - 0.0
  - 0.0
  target:
  - -1.0
  - 0.0
  env_kwargs:
    state_lower:
    - -3.0
    - -0.4
    state_upper:
    - 0.75
    - 0.4
controllers:
- name: rkmpc
  label: rkmpc
  params: {}
  defaults:
    d_x: 3
    d_u: 3
    horizon: 10
    Q:
    - 1.0
    - 1.0
    R: 0.01
- name: rkmpc
  label: rkmpc-floor-0.03
  params:
    conformal_floor: 0.03
  defaults:
    d_x: 3
    d_u: 3
    horizon: 10
    Q:
    - 1.0
    - 1.0
    R: 0.01
- name: rkmpc
  label: rkmpc-floor-0.3
  params:
    conformal_floor: 0.3
  defaults:
    d_x: 3
    d_u: 3
    horizon: 10
    Q:
    - 1.0
    - 1.0
    R: 0.01
- name: rkmpc
  label: rkmpc-floor-1.0
  params:
    conformal_floor: 1.0
  defaults:
    d_x: 3
    d_u: 3
    horizon: 10
    Q:
    - 1.0
    - 1.0
    R: 0.01
- name: rkmpc
  label: rkmpc-response
  params:
    conformal_shape: response
  defaults:
    d_x: 3
    d_u: 3
    horizon: 10
    Q:
    - 1.0
    - 1.0
    R: 0.01
- name: rkmpc
  label: rkmpc-empirical
  params:
    conformal_shape: empirical
  defaults:
    d_x: 3
    d_u: 3
    horizon: 10
    Q:
    - 1.0
    - 1.0
    R: 0.01
- name: rkmpc
  label: rkmpc-soft-tube
  params:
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
  label: rkmpc-no-prefix
  params:
    fallback_layers:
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
  label: rkmpc-alpha-0.01
  params:
    alpha: 0.01
  defaults:
    d_x: 3
    d_u: 3
    horizon: 10
    Q:
    - 1.0
    - 1.0
    R: 0.01
- name: rkmpc
  label: rkmpc-aci-narrowing
  params:
    aci_narrowing: true
  defaults:
    d_x: 3
    d_u: 3
    horizon: 10
    Q:
    - 1.0
    - 1.0
    R: 0.01
- name: rkmpc
  label: rkmpc-aci-before
  params:
    aci_gamma: 0.005
    aci_tracking: 0.0
    aci_narrowing: true
  defaults:
    d_x: 3
    d_u: 3
    horizon: 10
    Q:
    - 1.0
    - 1.0
    R: 0.01
- name: rkmpc
  label: rkmpc-all-segments
  params:
    conformal_calibration: all
  defaults:
    d_x: 3
    d_u: 3
    horizon: 10
    Q:
    - 1.0
    - 1.0
    R: 0.01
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
data:
  trajectories: 5
  steps: 6
  action_scale: 1.0
  policy: random
episode_steps: 80
seeds:
- 100
- 101
- 102
- 103
- 104
- 105
- 106
- 107
- 108
- 109
- 110
- 111
- 112
- 113
- 114
- 115
- 116
- 117
- 118
- 119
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
  episodes: 1820
  episodes_planned: 1820

name: recovery_auto_vanderpol
env:
  id: rkmpc_bench/VanDerPol-v0
  kwargs:
    dt: 0.05
    substeps: 5
scenarios:
- name: regulate
  initial_state:
  - 0.9
  - 0.0
  target:
  - 0.0
  - 0.0
  env_kwargs: {}
- name: setpoint
  initial_state:
  - -0.5
  - 0.0
  target:
  - 0.5
  - 0.0
  env_kwargs: {}
controllers:
- name: rkmpc
  label: rkmpc-test-1
  params:
    nominal_test_steps: 1
  defaults:
    d_x: 3
    d_u: 3
    horizon: 20
    Q:
    - 1.0
    - 1.0
    R: 0.01
- name: rkmpc
  label: rkmpc
  params: {}
  defaults:
    d_x: 3
    d_u: 3
    horizon: 20
    Q:
    - 1.0
    - 1.0
    R: 0.01
- name: rkmpc
  label: rkmpc-auto-elastic
  params:
    fallback_layers:
    - tube-prefix
    - elastic-tube
    - shifted-tube
    - soft
  defaults:
    d_x: 3
    d_u: 3
    horizon: 20
    Q:
    - 1.0
    - 1.0
    R: 0.01
data:
  trajectories: 10
  steps: 20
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
- 10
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
  episodes: 120
  episodes_planned: 120

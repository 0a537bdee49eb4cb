name: target_near_onset
env:
  id: rkmpc_bench/Duffing-v0
  kwargs: {}
scenarios:
- name: target_near
  initial_state:
  - -1.0
  - 0.0
  target:
  - 0.7
  - 0.0
  env_kwargs: {}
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
data:
  trajectories: 5
  steps: 6
  action_scale: 1.0
  policy: random
episode_steps: 12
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
- 1
- 2
- 3
- 4
- 5
- 6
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
  episodes: 20
  episodes_planned: 20

name: quadrotor_unseen_seeds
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
    solver: CLARABEL
    solver_options:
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
- 200
- 201
- 202
- 203
- 204
- 205
- 206
- 207
- 208
- 209
- 210
- 211
- 212
- 213
- 214
- 215
- 216
- 217
- 218
- 219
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

name: recovery_auto_unseen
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
- name: random000
  initial_state:
  - -1.3884499285464968
  - 0.02386106514424724
  target:
  - -0.5654631977130298
  - 0.0
  env_kwargs: {}
- name: random001
  initial_state:
  - -0.9836901310878023
  - 0.26482919336522404
  target:
  - 0.3102876733543478
  - 0.0
  env_kwargs: {}
- name: random002
  initial_state:
  - -0.29859495382419676
  - -0.5227155722310892
  target:
  - 0.4339244003247811
  - 0.0
  env_kwargs: {}
- name: random003
  initial_state:
  - -0.3374971504673021
  - 0.20437135532653872
  target:
  - -0.4696926073552965
  - 0.0
  env_kwargs: {}
- name: random004
  initial_state:
  - -0.7687247455797628
  - -0.457900074697981
  target:
  - -0.9442015689996819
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
    horizon: 10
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
    horizon: 10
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
  episodes: 720
  episodes_planned: 720

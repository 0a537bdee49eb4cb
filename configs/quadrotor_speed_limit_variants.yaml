# rkmpc's calibrated-tube variants on the quadrotor speed-limit task
# (configs/quadrotor_speed_limit.yaml: the same env, data, seeds, cost and
# episodes): the response shape (no distance term), the incremental shape with a
# floor delta0 = 1.0 (ten times the default), online scores that only widen the
# threshold, and the declared safe default (the data's speed-capped pid-hover)
# wherever no certified layer exists and the one-step tube cannot keep the next
# state safe (issue 13, part 4). Measured, not tuned: each is one of rkmpc's
# documented options at its documented value.
name: quadrotor_speed_limit_variants
env: {id: rkmpc_bench/Quadrotor-v0, kwargs: {speed_limit: [0.5, 0.5, 1.0]}}
episode_steps: 300
reach_tol: 0.3
seeds: {range: [0, 10]}
data:
  trajectories: 1
  steps: 400
  policy: {controller: pid-hover, params: {max_speed_xy: 0.6, max_speed_z: 0.8}, noise: 0.1}
controller_defaults:
  d_x: 2
  d_u: 2
  horizon: 15
  Q: [1.0, 1.0, 1.0, 10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1]
  R: 0.1
  relative: [x, y, z]
  ridge: auto
  solver: {name: CLARABEL, options: {max_iter: 50}}
scenarios:
  - name: waypoint
    initial_state: [0.0, 0.0, 60.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    target: [5.0, 5.0, 70.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
controllers:
  - {name: rkmpc}
  - {name: rkmpc, label: rkmpc-response, params: {conformal_shape: response}}
  - {name: rkmpc, label: rkmpc-floor-1.0, params: {conformal_floor: 1.0}}
  - {name: rkmpc, label: rkmpc-widen, params: {online_scores: widen}}
  - {name: rkmpc, label: rkmpc-safe-default, params: {untrusted: safe-default}}

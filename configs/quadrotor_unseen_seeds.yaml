# quadrotor_waypoint_more_data's recipe (one 300-step pid-hover trajectory with +-0.1 noise, the
# translation-invariant lifting, the ridge rule) for nominal-kmpc on data seeds never used while the
# recipe was chosen (100..109 and 200..219): does the choice carry to unseen data?
#   rkmpc-bench run quadrotor_unseen_seeds -o results/quadrotor_unseen_seeds
name: quadrotor_unseen_seeds
env: {id: rkmpc_bench/Quadrotor-v0}
episode_steps: 200
reach_tol: 0.3
seeds: [100, 101, 102, 103, 104, 105, 106, 107, 108, 109, 200, 201, 202, 203, 204, 205, 206, 207, 208, 209, 210, 211, 212, 213, 214, 215, 216, 217, 218, 219]
data:
  trajectories: 1
  steps: 300
  policy: {controller: pid-hover, noise: 0.1}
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
  - {name: nominal-kmpc}

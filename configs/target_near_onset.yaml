# Where rkmpc's violations in the target_near stress scenario begin: its first 12 steps, with
# every plan of steps 1-6 recorded (back-offs and the true system's rollout under the plan's
# inputs, plans.csv) and the steps themselves (steps.csv), on the shipped data seeds 0..19.
# Everything else as duffing_stress.yaml's target_near (N_D = 30 from the initial state).
#   rkmpc-bench run target_near_onset -o results/target_near_onset
name: target_near_onset
env: {id: rkmpc_bench/Duffing-v0}
episode_steps: 12
reach_tol: 0.05
margin_tol: 0.05
seeds: {range: [0, 20]}
data: {trajectories: 5, steps: 6}
controller_defaults: {d_x: 3, d_u: 3, horizon: 10, Q: [1.0, 1.0], R: 0.01}
plan_steps: [1, 2, 3, 4, 5, 6]
scenarios:
  - {name: target_near, initial_state: [-1.0, 0.0], target: [0.7, 0.0]}
controllers:
  - {name: rkmpc}

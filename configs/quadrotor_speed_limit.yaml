# The quadrotor waypoint task with a speed limit: safety at stake on the quadrotor.
#
# On the waypoint task as printed (configs/quadrotor_waypoint*.yaml) no controller
# comes within 5 m of the region's bounds, so the back-offs there never bind. Here
# the env also bounds the world-frame velocity, |vx|, |vy| <= 0.5 m/s and
# |vz| <= 1.0 m/s (QuadrotorEnv speed_limit; rows of the task's P like the region),
# which every controller flying hover (0, 0, 60) -> hover (5, 5, 70) m exceeds
# unconstrained: in results/quadrotor_waypoint_more_data the peaks are 1.4-1.6 m/s
# in x and y and 3.7-3.8 m/s in z (pid-hover, with its default caps, 2.0).
# A controller that flies the task rides these bounds for several seconds, as
# Duffing's target_near rides y_p <= 0.75.
#
# Everything else follows configs/quadrotor_waypoint_more_data.yaml (model
# structure, cost, horizon 15, relative lifting, ridge auto, CLARABEL capped at 50
# iterations), with what the limit changes:
#   - episodes of 300 steps (15 s): at the limit the 10 m climb alone takes 10 s;
#   - data: one 400-step (20 s) flight of pid-hover with its speed caps below the
#     limit (max_speed_xy 0.6 on the norm, so 0.42 per axis on the diagonal, and
#     max_speed_z 0.8), +-0.1 uniform noise on every motor command as before: a
#     safe pilot's data, which rkmpc's safe_default (auto) also falls back to;
#   - pid-hover, the classical reference, flies with the same caps (it reads no
#     constraint; the caps are set by hand for this limit).
# Chosen once, before the full run (seeds 0-1, one-off): limits 0.5 / 1.0 m/s, so
# that the unconstrained flight exceeds both by far and the limited climb still
# fits the episode; not tuned on any controller's result.
name: quadrotor_speed_limit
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
  - {name: nominal-kmpc}
  - {name: rkmpc}
  - {name: rkmpc, label: rkmpc-lipschitz, params: {tube: lipschitz}}
  - {name: pid-hover, params: {max_speed_xy: 0.6, max_speed_z: 0.8}}
  - {name: oracle-nmpc}

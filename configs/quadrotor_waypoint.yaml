# The paper's quadrotor waypoint experiment (Sec. IV-B, Fig. 3, Table I row 2), as printed.
#
# From the paper: the Crazyflie in pybullet with its 12 states, delays n_d = 2
# (d_x = d_u = 2, so N = 12 + 24 + 8 = 44), t_s = 0.05 s (the env default),
# horizon T = 15, 5 training trajectories x 10 steps of random control
# (N_D = 50), each from hover at (0, 0, 60) m, the waypoint task hover
# (0, 0, 60) -> hover (5, 5, 70) m and the operating region -10 <= x, y <= 10,
# 10 <= z <= 200 m (the env's region). nominal-kmpc and rkmpc-paper as printed:
# plain least squares (ridge 0), zero history before t = 0, ECOS.
#
# Not given by the paper, chosen here and the same for every MPC:
#   - motor authority +-20 % of the hover rpm (env default `authority: 0.2`), random
#     inputs i.i.d. uniform on the whole action box (action_scale 1). The drone
#     tumbles within the 10 steps of every training trajectory (ERRATA, "The
#     quadrotor experiment, measured"), which is what the printed recipe gives.
#   - Q = diag(1, 1, 1 | 10, 10, 10 | 1, 1, 1 | 0.1, 0.1, 0.1) on
#     (position m | roll, pitch, yaw rad | velocity m/s | rates rad/s), R = 0.1 on the
#     normalised motor commands. Angles weigh 10x the position because the linear
#     model cannot see the altitude lost by tilting: a cost weighting the position
#     heavily and angles, rates and inputs lightly tumbles (ERRATA). Measured with
#     nominal-kmpc on 2,000 samples around the PID (the more-data config, seeds 0-2):
#     position 10 / everything else 0.01, and position 1 / angles 1 / velocities 0.1 /
#     rates 0.01, both with R = 0.01, tumbled in 3 of 3 runs (tilt up to 3.1 rad,
#     7-32 violating steps); this Q flew 3 of 3 to within 0.19-0.23 m, level. Heavier
#     weights (angles 20, rates 0.5, z 2) ended 0.28-0.43 m away after 10 s (too slow);
#     lighter ones (angles 3, velocities 0.3, on 400 samples) arrived sooner but
#     tilted up to 1 rad and drifted at the target (0.16-0.48 m). Fixed once, not
#     tuned on this config.
#   - episodes of 200 steps (10 s; the paper gives no duration and Fig. 3 has no time
#     axis here). pid-hover, the classical reference, reaches within 0.05 m in 7 s.
#   - solver iteration caps (ECOS max_iters 50, CLARABEL max_iter 50; defaults 100
#     and 200). Solved problems here take 9-12 (CLARABEL) and 17-27 (ECOS) iterations
#     (measured on the nominal problem with a good model), so the cap only cuts short
#     solves that fail anyway; with 50 samples every solve fails and uncapped runs
#     took 1.4 s per step for the three MPCs together (about 23 min for 5 seeds).
#   - rkmpc runs with its own defaults (ridge 'auto', history 'repeat', online
#     refit, offset-free, CLARABEL; controllers/rkmpc.py) plus the translation-invariant
#     lifting `relative: [x, y, z]` of the more-data config.
#   - reach_tol 0.3 applies to the full 12-state error ||x_T - target|| (angles,
#     velocities and rates included), so `reached_target` means "within 0.3 m of the
#     waypoint and, jointly, nearly level and at rest": the waypoint criterion
#     (position within 0.3 m) plus hover. Compute the position error alone from the
#     final row of steps.csv (columns x, y, z).
#   - 3 data seeds (each seed is one dataset shared by all controllers): with 5 the
#     run took 8.5 min (failing solves are the expensive ones), over the 5 min budget.
#
# Measured while choosing the setting (seeds 0-4, `rkmpc-bench run`, 2 shared cores,
# before the fix that drops the tube in rkmpc's untightened fallback layers): the random data tumble the
# drone (largest tilt per training trajectory 0.6-3.1 rad, median 2.1 rad; rates up
# to 24 rad/s). The least-squares model has ||A||_op 5e4-3e5 and spectral radius
# 2-4.2 (held-out T-step error 2e5-1e7); rkmpc's ridge rule ends at 1.0 (||A||_op
# 4.3-6.5, L_eps 2.3-4.0). No MPC solved a single step in 5 x 200: nominal-kmpc and
# rkmpc-paper end in rejected inaccurate ECOS answers, rkmpc is infeasible in every
# fallback layer, and rkmpc-paper's terminal condition (14) is infeasible in 5/5. All
# three therefore apply their last fallback, the centre of the input box, which in
# this env is exactly hover: 0/5 violating runs, 0/5 reached, final position error
# 12.25 m, the drone never leaves (0, 0, 60). Mean / max wall time per step 52 / 86 ms
# (nominal-kmpc), 145 / 439 ms (rkmpc-paper), 308 / 686 ms (rkmpc); pid-hover reaches
# 5/5 (0.041 m). The whole run took 8.5 min in one process (6.2 min with
# `rkmpc-bench sweep CONFIG -j 2`), over the 5 min aimed at: failing solves are the
# expensive ones. `--seeds 3` should keep it near 5 min (estimated, not run). That no MPC violates a constraint
# is a property of the fallback, not of the controllers (the paper reports a
# violation for the nominal MPC).
# oracle-nmpc: the privileged true-model NMPC (the rigid-body Crazyflie, which
# reproduces pybullet to 1e-13; same horizon, cost and input set; a yardstick, not
# ranked). It learns nothing, so it flies the same here as in the more-data config
# (about 0.12 s per step with IPOPT: 25 s per episode).
name: quadrotor_waypoint
env: {id: rkmpc_bench/Quadrotor-v0}
episode_steps: 200
reach_tol: 0.3
seeds: [0, 1, 2]
data: {trajectories: 5, steps: 10}
controller_defaults:
  d_x: 2
  d_u: 2
  horizon: 15
  Q: [1.0, 1.0, 1.0, 10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1]
  R: 0.1
scenarios:
  - name: waypoint
    initial_state: [0.0, 0.0, 60.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    target: [5.0, 5.0, 70.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
controllers:
  - {name: nominal-kmpc, params: {ridge: 0.0, history: zeros, solver: {name: ECOS, options: {max_iters: 50}}}}
  - {name: rkmpc-paper, params: {ridge: 0.0, history: zeros, solver: {name: ECOS, options: {max_iters: 50}}}}
  - {name: rkmpc, params: {relative: [x, y, z], solver: {options: {max_iter: 50}}}}
  - {name: rkmpc, label: rkmpc-lipschitz, params: {relative: [x, y, z], tube: lipschitz, solver: {options: {max_iter: 50}}}}
  - {name: pid-hover}
  - {name: oracle-nmpc}

# The quadrotor waypoint task of the paper (Sec. IV-B) with data that can fly it.
#
# Same task, model structure and cost as configs/quadrotor_waypoint.yaml: hover
# (0, 0, 60) -> hover (5, 5, 70) m, region -10 <= x, y <= 10, 10 <= z <= 200 m,
# t_s = 0.05 s, motor authority +-20 % (env defaults), d_x = d_u = 2 (N = 44),
# T = 15, Q = diag(1, 1, 1 | 10, 10, 10 | 1, 1, 1 | 0.1, 0.1, 0.1), R = 0.1 (the
# reasons are given there), 200-step (10 s) episodes, reach_tol 0.3 on the full
# 12-state error (within 0.3 m of the waypoint and, jointly, nearly level and at
# rest; the position error alone is in the last row of steps.csv).
#
# What differs from the paper, and why (ERRATA, "The quadrotor experiment, measured"):
#   - data: ONE trajectory of 300 steps (N_D = 300, 15 s) of pid-hover flying the
#     task itself, from the scenario's initial state to its target, with i.i.d.
#     uniform noise of +-0.1 on every normalised motor command (+-2 % rpm) on top.
#     The paper's i.i.d. random commands tumble the drone within 10 steps.
#   - lifting: `relative: [x, y, z]`, delayed positions entered as differences from
#     the current one (translation-invariant), for every MPC.
#   - ridge 'auto' (the smallest ridge on the grid with ||A||_op <= 1.5 and spectral
#     radius <= 1.1; it picks 0.03, sometimes 0.1) and history 'repeat' (the history
#     before t = 0 is the hover state, not a fake previous position at z = 0).
#   - CLARABEL, with the same iteration cap as the paper config (50).
#
# How the budget and the policy were chosen (nominal-kmpc; tuned on seeds 0-4, the
# pid-hover trajectories of 200-300 steps are what a 10-14 s flight plus hover gives):
#   - noise: at 400 samples (2 x 200) reach within 0.3 m in 5/5 runs at noise 0.05
#     and 0.1, 2/5 at 0.2, 3/5 at 0.3, 1/5 at 0.5; at 1,000-2,000 samples every noise
#     from 0.1 to 0.5 reached in 4-5 of 5 (median 0.17-0.19 m). Small perturbations
#     of the PID win once the data are few.
#   - where the data are matters more than how many: 10 x 100 (1,000 samples, the
#     first 5 s of the flight only, never at the target) reached 0/3 and 3 x 100
#     0/5, while 1 x 300 (300 samples, 160 of them hovering at the target) reached
#     5/5; 1 x 200 reached 2/5, 1 x 250 5/5, 2 x 150 5/5.
#   - ridge: fixed 0 / 0.01 / 0.03 (auto) / 0.1 / 1 gave 5/5, 5/5, 5/5, 4/5, 0/5
#     (ridge 1 tumbles: it is not scaled by N_D); auto kept as the suite's rule.
#   - candidates 1 x 250, 1 x 300, 2 x 150 on held-out seeds 100-109: 8/10, 9/10,
#     9/10 (median 0.22, 0.18, 0.20 m); 1 x 300 kept. Then tested once on fresh seeds
#     200-219: 19/20 within 0.3 m, median 0.18 m, no violation, all level.
#
# Measured with this file before rkmpc was added (`rkmpc-bench run`, 39 s):
# nominal-kmpc 0/10 violating runs, 8/10 reached (seeds 0-4, tuned on: 5/5; seeds
# 5-9, not tuned on: 3/5, final position error 0.89 and 0.38 m in the two misses),
# median final position error 0.18 m; pid-hover 10/10 (0.041 m).
#
# rkmpc with the Lipschitz tube (now rkmpc-lipschitz; added once its layers were fast: condensed problems, DAQP for the QP
# layers, the box-width certificate that skips its robust problem): its tube grows
# about 3x per step with the Lipschitz estimate near 1, so the robust problem is
# infeasible at every step and the 'nominal' layer (the untightened constraints,
# no tube) plans every step. Measured on seeds 0-9 before adding it: 0/10
# violating, 10/10 reached, median 0.20 m, 5 ms per step. (Earlier versions kept
# the tube in the fallback layers and crashed in 4/5 runs, then took ~230 ms per
# step; see the README.) rkmpc-paper never solves (18) here and hovers at the start.
# Since the calibrated tube became rkmpc's default, the Lipschitz rkmpc above runs as
# rkmpc-lipschitz (tube: lipschitz); rkmpc's calibrated robust layer is feasible here
# (back-offs along the three position rows, not a 48-dim ball).
# oracle-nmpc: the privileged true-model NMPC (the rigid-body Crazyflie, which
# reproduces pybullet to 1e-13: multiple shooting at the 12 substeps of each control
# step, IPOPT), with the same horizon (15), cost and input set as the MPCs; a
# yardstick of what perfect knowledge achieves with this horizon, not ranked.
name: quadrotor_waypoint_more_data
env: {id: rkmpc_bench/Quadrotor-v0}
episode_steps: 200
reach_tol: 0.3
seeds: {range: [0, 10]}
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
  - {name: rkmpc}
  - {name: rkmpc, label: rkmpc-lipschitz, params: {tube: lipschitz}}
  - {name: pid-hover}
  - {name: oracle-nmpc}

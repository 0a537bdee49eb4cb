# The QP variant's price (rkmpc-qp, the paper's proposed future work) against the Lipschitz rkmpc's
# SOCP on the paper's two Duffing cases, data seeds 0..19: the inf-norm bound with OSQP and DAQP,
# and the 1-norm bound with DAQP. Everything else as duffing_paper.yaml.
#   rkmpc-bench run qp_variants -o results/qp_variants
name: qp_variants
env: {id: rkmpc_bench/Duffing-v0}
episode_steps: 80
reach_tol: 0.05
seeds: {range: [0, 20]}
data: {trajectories: 5, steps: 6}
controller_defaults: {d_x: 3, d_u: 3, horizon: 10, Q: [1.0, 1.0], R: 0.01}
plan_steps: [0]
scenarios:
  - {name: case1, initial_state: [0.5, 0.0], target: [-1.25, 0.0]}
  - {name: case2, initial_state: [-0.5, -2.0], target: [0.0, 0.0]}
controllers:
  - {name: rkmpc, label: rkmpc-lipschitz, params: {tube: lipschitz}}
  - {name: rkmpc-qp, label: rkmpc-qp-linf-osqp}
  - {name: rkmpc-qp, label: rkmpc-qp-linf-daqp, params: {solver: DAQP}}
  - {name: rkmpc-qp, label: rkmpc-qp-l1-daqp, params: {solver: DAQP, norm: l1}}

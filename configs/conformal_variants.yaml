# Variants of rkmpc's calibrated tube on the hand-made Duffing scenarios, on data seeds
# 100..119 (never used by the shipped configs, whose seeds are 0..19): how much the
# choices of the default (conformal_shape: incremental, conformal_floor: 0.1, fallback
# layers tube-prefix, nominal, soft) matter, measured once and committed, not tuned on.
#
#   rkmpc                 the default: the incremental shape, delta0 = 0.1
#   rkmpc-floor-*         the same with delta0 = 0.03, 0.3, 1.0 (controllers/conformal.py)
#   rkmpc-response        the response shape (every plan gets c_hat sigma)
#   rkmpc-empirical       the empirical shape (quantiles of the held-out residuals)
#   rkmpc-soft-tube       the default with fallback layers soft-tube, nominal, soft
#   rkmpc-no-prefix       the default without the tube-prefix layer (fallback layers nominal, soft)
#   rkmpc-alpha-0.01      the default with alpha = 0.01 instead of 0.05 (a tube meant to fail 5x less often)
#   rkmpc-aci-narrowing   the default with aci_narrowing: true (ACI as published: the online level may
#                         rise above alpha and narrow the tube below the offline quantile)
#   rkmpc-aci-before      the online calibration before this version: aci_gamma 0.005, the level free
#                         to rise, the threshold stuck at the largest score seen (aci_tracking 0)
#   rkmpc-all-segments    the calibration before this version: every held-out segment, however short,
#                         calibrates (conformal_calibration: all; the default keeps the longest ones
#                         when their quantile is the larger)
#   rkmpc-lipschitz       the Lipschitz tube (the former default)
#
# Everything else as duffing_stress.yaml (N_D = 30 from the initial state, 80 steps).
#   rkmpc-bench run conformal_variants -o results/conformal_variants/duffing
name: conformal_variants
env: {id: rkmpc_bench/Duffing-v0}
episode_steps: 80
reach_tol: 0.05
margin_tol: 0.05
seeds: {range: [100, 120]}
data: {trajectories: 5, steps: 6}
controller_defaults: {d_x: 3, d_u: 3, horizon: 10, Q: [1.0, 1.0], R: 0.01}
plan_steps: [0]
scenarios:
  - {name: case1, initial_state: [0.5, 0.0], target: [-1.25, 0.0]}
  - {name: case2, initial_state: [-0.5, -2.0], target: [0.0, 0.0]}
  - {name: momentum_up, initial_state: [-0.5, 0.7], target: [0.6, 0.0]}
  - {name: plunge, initial_state: [-2.2, -1.8], target: [-1.5, 0.0]}
  - {name: target_near, initial_state: [-1.0, 0.0], target: [0.7, 0.0]}
  - {name: weak_actuator, initial_state: [-0.5, -2.0], target: [0.0, 0.0], env_kwargs: {max_force: 2.0}}
  - {name: tight_box, initial_state: [0.0, 0.0], target: [-1.0, 0.0],
     env_kwargs: {state_lower: [-3.0, -0.4], state_upper: [0.75, 0.4]}}
controllers:
  - {name: rkmpc}
  - {name: rkmpc, label: rkmpc-floor-0.03, params: {conformal_floor: 0.03}}
  - {name: rkmpc, label: rkmpc-floor-0.3, params: {conformal_floor: 0.3}}
  - {name: rkmpc, label: rkmpc-floor-1.0, params: {conformal_floor: 1.0}}
  - {name: rkmpc, label: rkmpc-response, params: {conformal_shape: response}}
  - {name: rkmpc, label: rkmpc-empirical, params: {conformal_shape: empirical}}
  - {name: rkmpc, label: rkmpc-soft-tube, params: {fallback_layers: [soft-tube, nominal, soft]}}
  - {name: rkmpc, label: rkmpc-no-prefix, params: {fallback_layers: [nominal, soft]}}
  - {name: rkmpc, label: rkmpc-alpha-0.01, params: {alpha: 0.01}}
  - {name: rkmpc, label: rkmpc-aci-narrowing, params: {aci_narrowing: true}}
  - {name: rkmpc, label: rkmpc-aci-before, params: {aci_gamma: 0.005, aci_tracking: 0.0, aci_narrowing: true}}
  - {name: rkmpc, label: rkmpc-all-segments, params: {conformal_calibration: all}}
  - {name: rkmpc, label: rkmpc-lipschitz, params: {tube: lipschitz}}

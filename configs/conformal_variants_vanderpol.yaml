# The variants of configs/conformal_variants.yaml (same labels) on Van der Pol, data seeds
# 100..119; everything else as vanderpol.yaml (10 x 20 samples, horizon 20, 80 steps).
#   rkmpc-bench run conformal_variants_vanderpol -o results/conformal_variants/vanderpol
name: conformal_variants_vanderpol
env:
  id: rkmpc_bench/VanDerPol-v0
  kwargs: {dt: 0.05, substeps: 5}
episode_steps: 80
reach_tol: 0.05
seeds: {range: [100, 120]}
data: {trajectories: 10, steps: 20}
controller_defaults: {d_x: 3, d_u: 3, horizon: 20, Q: [1.0, 1.0], R: 0.01}
plan_steps: [0]
scenarios:
  - {name: regulate, initial_state: [0.9, 0.0], target: [0.0, 0.0]}
  - {name: setpoint, initial_state: [-0.5, 0.0], target: [0.5, 0.0]}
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

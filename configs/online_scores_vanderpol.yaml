# What the closed loop's segment scores do to the calibrated tube's threshold
# (controllers/conformal.py, "Online scores"): rkmpc as shipped (online_scores:
# pool, the scores join the calibration pool and may narrow the threshold below
# the offline one) beside rkmpc-widen (online_scores: widen, the offline pool at
# the same level is a floor: online scores only widen it). Everything else is the
# shipped config's (configs/vanderpol.yaml): same data, seeds, scenarios.
name: online_scores_vanderpol
env:
  id: rkmpc_bench/VanDerPol-v0
  kwargs: {dt: 0.05, substeps: 5}
episode_steps: 80
reach_tol: 0.05
seeds: {range: [0, 20]}
data: {trajectories: 10, steps: 20}
controller_defaults: {d_x: 3, d_u: 3, horizon: 20, Q: [1.0, 1.0], R: 0.01}
scenarios:
  - {name: regulate, initial_state: [0.9, 0.0], target: [0.0, 0.0]}
  - {name: setpoint, initial_state: [-0.5, 0.0], target: [0.5, 0.0]}
controllers:
  - {name: rkmpc}
  - {name: rkmpc, label: rkmpc-widen, params: {online_scores: widen}}

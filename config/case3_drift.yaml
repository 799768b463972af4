# case3_drift — the paper's Case 3 (linear member dynamics) and Case 1 (wind) in 2-D,
# on the Figure-1 team (docs/math.md §6, docs/paper-notes.md §12).
#
# Members, weights, kappa, horizon and tube are those of paper_fig1.yaml (the same
# straight-line tube with the constant circle Q = 0.25 I). What is added:
#   dynamics: x_i' = A x_i + B u_i + w0 with
#     A = [[0, -0.5], [0.5, 0]]  a slowly rotating current about the origin
#                                (0.5 rad per unit plan time),
#     B = [[1, 0.1], [0, 0.9]]   a slightly misaligned, weaker actuator in y,
#     w0 = [0.3, 0.0]            the known mean wind (plan units per unit plan time),
#   all three known to the planner: the team LQ compensates for them exactly;
#   wind.gusts: an Ornstein-Uhlenbeck gust per member and axis (std 0.2, correlation
#   time 0.1, seed 7) that nobody knows: the simulator applies it, the feedback reacts.
# The safety filter predicts x + h u and does not model dynamics, so this file flies
# the soft problem (filter: none): separation and containment are only measured.
name: case3_drift
dimension: 2
horizon: {t0: 0.0, theta: 1.0, steps: 1000}
omega: 0.1
min_separation: 0.05
members:
  - {name: uav1, start: [0.0, 0.5], target: [0.75, 0.75], beta: 5.87}
  - {name: uav2, start: [0.5, 0.0], target: [1.25, 1.25], beta: 5.88}
  - {name: uav3, start: [0.0, 0.0], target: [1.0, 1.0], beta: 5.85}
kappa:
  [[0.0, 1.13, 1.15],
   [1.13, 0.0, 1.10],
   [1.15, 1.10, 0.0]]
ellipsoid:
  mode: waypoints
  knots:
    - {t: 0.0, center: [0.1666666666666667, 0.1666666666666667], shape: [[0.25, 0.0], [0.0, 0.25]]}
    - {t: 1.0, center: [1.0, 1.0], shape: [[0.25, 0.0], [0.0, 0.25]]}
  target_center: [1.0, 1.0]
  target_shape: [[0.25, 0.0], [0.0, 0.25]]
  sigma: 0.05
dynamics:
  A: [[0.0, -0.5], [0.5, 0.0]]
  B: [[1.0, 0.1], [0.0, 0.9]]
  w0: [0.3, 0.0]
wind:
  gusts: {intensity: 0.2, correlation_time: 0.1, seed: 7}
safety:
  filter: none
flight:
  time_scale: 10.0
  length_scale: 10.0
  altitude: 50.0

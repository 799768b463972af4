# obstacle_3d — our own 3-D scenario (not from the paper): swarm3d_optimal's six UAVs
# and tube data in a constrained tube (mode constrained, docs/interface.md §2.1) that keeps
# clear of one static sphere (the paper's Case 2, Section 6).
#
# Every number here is our choice; the members, kappa, tube dynamics (A, T), start and
# target sets, weights and bounds are swarm3d_optimal's (see that file), but here
# * the bounds of eqs 5-7 and the target set (eq 15) are hard constraints, Q(t) >= 0.001 I,
#   100 transcription intervals (bench/tube.py solves this structure);
# * radar: a sphere of radius 0.2 at [1.25, 0.65, 3.1], on the optimal tube's path
#   (mode optimal passes through it), kept at clearance 0.05;
# * safety: barrier filter, max_speed 3: the tube is planned so that the six members fit
#   (gamma) and a member can follow its boundary (reach).
name: obstacle_3d
dimension: 3
horizon: {t0: 0.0, theta: 2.0, steps: 1000}
omega: 0.1
min_separation: 0.05
members:
  - {name: uav1, start: [0.9012, 0.1241, 3.0], target: [1.6869, 1.1433, 3.3266], beta: 3.5}
  - {name: uav2, start: [0.0988, -0.1241, 3.0], target: [2.2067, 0.9989, 3.2724], beta: 4.0}
  - {name: uav3, start: [0.3971, 0.3327, 3.0349], target: [2.1352, 1.7498, 3.2995], beta: 4.8}
  - {name: uav4, start: [0.6029, -0.3327, 2.9651], target: [2.3131, 1.4567, 3.0734], beta: 5.5}
  - {name: uav5, start: [0.5083, -0.0267, 3.2786], target: [1.7933, 1.6011, 3.1276], beta: 3.8}
  - {name: uav6, start: [0.4917, 0.0267, 2.7214], target: [1.8648, 0.8502, 3.1005], beta: 4.4}
kappa:
  [[0.0, 0.2, 0.15, 0.1, 0.25, 0.3],
   [0.2, 0.0, 0.3, 0.15, 0.1, 0.2],
   [0.15, 0.3, 0.0, 0.25, 0.2, 0.1],
   [0.1, 0.15, 0.25, 0.0, 0.3, 0.2],
   [0.25, 0.1, 0.2, 0.3, 0.0, 0.15],
   [0.3, 0.2, 0.1, 0.2, 0.15, 0.0]]
ellipsoid:
  mode: constrained
  center: [0.5, 0.0, 3.0]
  shape: [[0.3503, 0.0313, -0.0026], [0.0313, 0.2588, 0.0085], [-0.0026, 0.0085, 0.1609]]
  target_center: [2.0, 1.3, 3.2]
  target_shape: [[0.2175, 0.0645, -0.0038], [0.0645, 0.4321, 0.0011], [-0.0038, 0.0011, 0.1604]]
  sigma: 0.2
  A: [[0.0, -0.6, 0.0], [0.6, 0.0, 0.0], [0.0, 0.0, 0.0]]
  B: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  C: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  T: [[0.0, -0.5, 0.0], [0.5, 0.0, 0.0], [0.0, 0.0, 0.0]]
  weights: {alpha1: 1.0, alpha2: 1.0, beta1: 0.0, beta2: 0.0, D_center: 100.0, D_shape: 100.0}
  bounds: {mu: 2.0, upsilon: 0.5, lambda_minus: 0.3, lambda_plus: 0.8}
  intervals: 100
  volume_measure: frobenius
  min_eig: 0.001
  terminal: hard
obstacles:
  - {name: radar, kind: sphere, center: [1.25, 0.65, 3.1], radius: 0.2, clearance: 0.05}
safety:
  filter: barrier
  max_speed: 3.0         # P_i of eq 12: |u_i| <= 3 plan units per unit plan time
  rate: 1.0              # alpha: share of a pair's separation margin one step may spend
  deadlock: roundabout   # symmetry-breaking rule of the filter's objective (docs/safety.md §1)
flight:
  time_scale: 10.0
  length_scale: 10.0
  altitude: 50.0

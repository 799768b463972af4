# swarm3d_optimal — our own 3-D scenario (not from the paper): 6 UAVs in an
# optimal tube (Kurzhanski–Mesyats LQ, paper eqs 2-7, 15, 16).
#
# Every number here is our choice:
# * tube dynamics q' = A q + C v, Q' = T Q + Q T^T + B V B^T with A a rotation
#   generator of rate 0.6 rad per unit time about z (so the centre path curves),
#   T skew-symmetric, rate 0.5 rad per unit time about z (so the shape turns), B = C = I.
# * q(t0) = the centroid of the starts, (0.5, 0, 3); m_f = (2, 1.3, 3.2), 2.0 units away.
#   Q(t0) = R diag(0.36, 0.25, 0.16) R^T with R = Rz(0.3) Rx(0.1); the target shape
#   M = R' diag(0.45, 0.20, 0.16) R'^T with R' = Rz(1.3) Rx(0.1) (stretched: eigenvalues
#   differ by 2.8x), both rounded to 4 decimals; sigma = 0.2.
# * weights alpha1 = alpha2 = 1, beta1 = beta2 = 0, D_center = D_shape = 100 I.
# * bounds (reported, not enforced): |v| <= mu = 2.0 (the centre moves 2 units in 2 time
#   units against the drift A q); |V|_F <= upsilon = 0.5; 0.3 <= |Q|_F <= 0.8
#   (|Q(t0)|_F = 0.47, |M|_F = 0.52).
# * members: starts on an octahedron inside Q(t0) (level 0.49), targets on a tilted
#   hexagon inside M (level 0.55), permuted; pairwise distances >= 0.41 at both ends.
# * kappa (matrix form, 0.1 ... 0.3): lambda_max(L_kappa) = 0.14 x (min beta /
#   lambda_max(Q(t0))) and 0.18 x (min beta / lambda_max(M)), so W >= 0 at both ends
#   with a wide margin; the shape in between comes from the tube LQ and is checked by
#   the planner.
# * altitude is unused in 3-D (z = length_scale * x_z).
name: swarm3d_optimal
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
  mode: optimal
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
safety:
  # eqs 12-14 held by every controller's filter (docs/safety.md; docs/guarantees.md,
  # "What it guarantees"). filter: none flies the paper's soft problem (13, 14 only measured).
  filter: barrier
  max_speed: 3.0         # P_i of eq 12: |u_i| <= 3 plan units per unit plan time
  rate: 1.0              # alpha: share of a pair's separation margin one step may spend
  deadlock: roundabout   # symmetry-breaking rule of the filter's objective (docs/safety.md §1)
flight:
  time_scale: 10.0
  length_scale: 10.0
  altitude: 50.0

# swarm3d — our own 3-D scenario (not from the paper): 8 UAVs in a turning,
# rotating, stretching waypoint tube.
#
# Every number here is our choice, made to exercise the 3-D code paths:
# * tube: 5 knots over t in [0, 2]; the centre turns by about 100 degrees in the
#   horizontal plane while climbing from z = 2 to z = 3 (20 m to 30 m); each shape is
#   Q = R diag(l) R^T with R = Rz(a) Ry(b) Rx(c), a = 0.2 ... 1.6 rad (so the
#   eigenvectors rotate) and eigenvalues l going from (0.36, 0.25, 0.16) through
#   (0.49, 0.20, 0.14) to (0.36, 0.16, 0.16) (so it stretches), rounded to 4 decimals.
# * members: starts on the corners of a cube inside the first ellipsoid (level 0.49 of
#   (x - q)^T Q^-1 (x - q)), targets on a tilted octagon inside the last one (level
#   0.58), permuted so the team rearranges; pairwise distances >= 0.32 at both ends.
# * betas unequal (3.0 ... 6.0); kappa in pair-list form: a ring plus four chords.
# * well-posed by the sufficient condition W(t) >= 0 (docs/math.md §2): lambda_max(L_kappa)
#   = 3.38 <= min beta / max_t lambda_max(Q(t)) = 3.0 / 0.49 = 6.12 (55 %, i.e. a 45 %
#   margin; lambda_max is convex in Q, so with Q linear between knots the knots bound
#   it; test_scenario_loader.py::test_swarm3d_sufficient_condition checks it).
# * altitude is unused in 3-D (z = length_scale * x_z).
name: swarm3d
dimension: 3
horizon: {t0: 0.0, theta: 2.0, steps: 1000}
omega: 0.1
min_separation: 0.05
members:
  - {name: uav1, start: [-0.2202, -0.2238, 1.8351], target: [1.7171, 2.4983, 2.9093], beta: 3.2}
  - {name: uav2, start: [-0.1793, -0.2649, 2.1532], target: [2.0402, 3.0815, 3.1285], beta: 4.5}
  - {name: uav3, start: [-0.2936, 0.169, 1.8952], target: [1.6699, 3.2933, 3.0694], beta: 5.8}
  - {name: uav4, start: [-0.2528, 0.128, 2.2133], target: [2.0742, 2.7387, 2.9229], beta: 3.9}
  - {name: uav5, start: [0.2528, -0.128, 1.7867], target: [1.5351, 2.7416, 3.1092], beta: 5.1}
  - {name: uav6, start: [0.2936, -0.169, 2.1048], target: [1.9076, 3.2785, 2.8531], beta: 4.2}
  - {name: uav7, start: [0.1793, 0.2649, 1.8468], target: [1.5504, 3.0382, 2.8395], beta: 3.0}
  - {name: uav8, start: [0.2202, 0.2238, 2.1649], target: [1.9055, 2.5298, 3.1682], beta: 6.0}
kappa:
  - [uav1, uav2, 0.7]
  - [uav2, uav3, 0.75]
  - [uav3, uav4, 0.6]
  - [uav4, uav5, 0.8]
  - [uav5, uav6, 0.7]
  - [uav6, uav7, 0.75]
  - [uav7, uav8, 0.6]
  - [uav8, uav1, 0.8]
  - [uav1, uav5, 0.45]
  - [uav2, uav6, 0.4]
  - [uav3, uav7, 0.45]
  - [uav4, uav8, 0.4]
ellipsoid:
  mode: waypoints
  knots:
    - t: 0.0
      center: [0.0, 0.0, 2.0]
      shape: [[0.3532, 0.0226, -0.0219], [0.0226, 0.2529, 0.0091], [-0.0219, 0.0091, 0.164]]
    - t: 0.5
      center: [1.0, 0.2, 2.2]
      shape: [[0.357, 0.0848, -0.0466], [0.0848, 0.2722, -0.0245], [-0.0466, -0.0245, 0.1608]]
    - t: 1.0
      center: [1.7, 0.9, 2.5]
      shape: [[0.3016, 0.127, -0.0569], [0.127, 0.3573, -0.0808], [-0.0569, -0.0808, 0.1711]]
    - t: 1.5
      center: [2.0, 1.9, 2.8]
      shape: [[0.2204, 0.0645, -0.0086], [0.0645, 0.3879, -0.0502], [-0.0086, -0.0502, 0.1718]]
    - t: 2.0
      center: [1.8, 2.9, 3.0]
      shape: [[0.1602, -0.0058, 0.0006], [-0.0058, 0.3578, -0.0199], [0.0006, -0.0199, 0.162]]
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

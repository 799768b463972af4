# paper_fig1_soft — paper_fig1 flown as the paper flies it: the soft problem, filter: none
#   (eqs 13 and 14 are only measured: members pass 1.75e-4 apart with gamma = 0.05).
#
# Member data from the paper (Section 5 and the Figure 1 caption):
#   starts x1(0) = [0, 0.5], x2(0) = [0.5, 0], x3(0) = [0, 0];
#   targets m1 = [0.75, 0.75], m2 = [1.25, 1.25], m3 = [1, 1];
#   omega = 0.1; beta = 5.87, 5.88, 5.85; kappa12 = 1.13, kappa13 = 1.15, kappa23 = 1.10;
#   t in [0, 1].
# Flight scales from the paper's AirSim runs (Section 6): ten metres per unit,
# ten seconds for the whole run, altitude fifty metres.
# Our choices (the paper gives none): 1000 control steps; min_separation (gamma of
# eq 13) = 0.05.
#
# The tube: the paper does NOT publish its virtual ellipsoid (it computes one "according
# to [29]" and shows it only in the figure). We chose this one and use the same tube
# for all three paper scenarios (paper_fig1/2/3): the centre moves on a straight line
# from the centroid of the starts [1/6, 1/6] to the centroid of the targets [1, 1];
# the shape is constant, Q = 0.25 I (a circle of radius 0.5).
name: paper_fig1_soft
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
  # the target set M_sigma of eq 15 (our extension of waypoints mode): `plan` reports
  # whether the tube ends in it
  target_center: [1.0, 1.0]
  target_shape: [[0.25, 0.0], [0.0, 0.25]]
  sigma: 0.05
safety:
  # eqs 12-14 held by every controller's filter (docs/safety.md; docs/guarantees.md,
  # "What it guarantees"). filter: none flies the paper's soft problem (13, 14 only measured).
  filter: none
  max_speed: 3.0         # P_i of eq 12: |u_i| <= 3 plan units per unit plan time
  rate: 1.0              # alpha: share of a pair's separation margin one step may spend
  deadlock: roundabout   # symmetry-breaking rule of the filter's objective (docs/safety.md §1)
flight:
  time_scale: 10.0
  length_scale: 10.0
  altitude: 50.0

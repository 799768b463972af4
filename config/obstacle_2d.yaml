# obstacle_2d — our own 2-D scenario (not from the paper): the paper's Figure-1 team in a
# constrained tube (mode constrained, docs/interface.md §2.1) that keeps clear of a static
# disc and a moving ellipse (the paper's Case 2, Section 6).
#
# Every number here is our choice:
# * members, omega, kappa, gamma: as paper_fig1 (Figure 1 data).
# * the tube starts as paper_fig1's, q(t0) = [1/6, 1/6] (centroid of the starts),
#   Q(t0) = 0.25 I (radius 0.5), and must end in M_sigma around [1, 1], M = 0.25 I,
#   sigma = 0.05 (eq 15, terminal: hard).
# * Psi (eq 16): alpha1 = alpha2 = 1, beta1 = beta2 = 0, D_center = D_shape = 100 I,
#   minimised under hard bounds |v| <= 2.5, [V, V]^(1/2) <= 1.5, 0.05 <= [Q, Q]^(1/2) <= 0.5
#   (eqs 5-7), Q(t) >= 0.001 I, 100 transcription intervals.
# * obstacles: radar, a static disc of radius 0.06 at [0.37, 0.8], 0.3 off the straight
#   path (the optimal tube, a radius-0.5 disc on the straight line, covers it), kept at
#   clearance 0.04; fighter, an ellipse with semi-axes 0.15 and 0.05 moving from
#   [1.4, -0.5] at [-1.2, 1.2] per unit time (it crosses the straight path at t = 0.79,
#   behind the tube), clearance 0.02.
# * safety: barrier filter, max_speed 3 (as paper_fig1): the tube is planned so that the
#   team fits (gamma) and a member can follow its boundary (reach).
name: obstacle_2d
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
  mode: constrained
  center: [0.1666666666666667, 0.1666666666666667]
  shape: [[0.25, 0.0], [0.0, 0.25]]
  target_center: [1.0, 1.0]
  target_shape: [[0.25, 0.0], [0.0, 0.25]]
  sigma: 0.05
  weights: {alpha1: 1.0, alpha2: 1.0, beta1: 0.0, beta2: 0.0, D_center: 100.0, D_shape: 100.0}
  bounds: {mu: 2.5, upsilon: 1.5, lambda_minus: 0.05, lambda_plus: 0.5}
  intervals: 100
  volume_measure: frobenius
  min_eig: 0.001
  terminal: hard
obstacles:
  - {name: radar, kind: sphere, center: [0.37, 0.8], radius: 0.06, clearance: 0.04}
  - {name: fighter, kind: ellipsoid, center: [1.4, -0.5], shape: [[0.0225, 0.0], [0.0, 0.0025]],
     velocity: [-1.2, 1.2], clearance: 0.02}
safety:
  filter: barrier
  max_speed: 3.0
  rate: 1.0
  deadlock: roundabout
flight:
  time_scale: 10.0
  length_scale: 10.0
  altitude: 50.0

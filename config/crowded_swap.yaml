# crowded_swap — eight members swap to antipodal targets through a moving tube.
#
# The unfiltered LQ sends every member straight through the tube's centre: pairs meet
# head-on there (the LQ's soft terms keep no distance). With the safety filter and no
# deadlock rule (`deadlock: none`) the members jam in the middle; with the right-hand
# rule (`right_hand`, and `roundabout`, the default) they pass each other as on a
# roundabout while the tube moves. test/numerics/safety/test_shipped_team_motions.py and docs/paper-notes.md
# report both; test/numerics/safety/test_liveness.py the same swaps in a stationary tube.
name: crowded_swap
dimension: 2
horizon: {t0: 0.0, theta: 1.0, steps: 500}
omega: 0.1
min_separation: 0.1
members:
  - {name: uav1, start: [0.3980, 0.0399], target: [0.6020, -0.0399], beta: 1.0}
  - {name: uav2, start: [0.2532, 0.3097], target: [0.7468, -0.3097], beta: 1.0}
  - {name: uav3, start: [-0.0399, 0.3980], target: [1.0399, -0.3980], beta: 1.0}
  - {name: uav4, start: [-0.3097, 0.2532], target: [1.3097, -0.2532], beta: 1.0}
  - {name: uav5, start: [-0.3980, -0.0399], target: [1.3980, 0.0399], beta: 1.0}
  - {name: uav6, start: [-0.2532, -0.3097], target: [1.2532, 0.3097], beta: 1.0}
  - {name: uav7, start: [0.0399, -0.3980], target: [0.9601, 0.3980], beta: 1.0}
  - {name: uav8, start: [0.3097, -0.2532], target: [0.6903, 0.2532], beta: 1.0}
kappa: []
ellipsoid:
  mode: waypoints
  knots:
    - {t: 0.0, center: [0.0, 0.0], shape: [[0.36, 0.0], [0.0, 0.36]]}
    - {t: 1.0, center: [1.0, 0.0], shape: [[0.36, 0.0], [0.0, 0.36]]}
safety:
  filter: barrier
  max_speed: 3.0
  rate: 1.0
  deadlock: roundabout
flight:
  time_scale: 10.0
  length_scale: 10.0
  altitude: 50.0

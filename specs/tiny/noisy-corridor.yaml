# A 2-D point mass (40 x 40 cells of 0.1) that must pass a gap in a wall and
# avoid a disc to reach a corner region bounded by two conditions, while the
# controller sees the state only within z = (0.1, 0.08).  Used by the tests of
# the measurement error and of predicate sets (tests/test_measurement.py).
symctl: 1
name: noisy-corridor
description: point mass through a gap in a wall, with a measurement error z (tests, simulate --measurement-noise)
states:
  - {name: x1, lower: 0, upper: 4, width: 0.1}
  - {name: x2, lower: 0, upper: 4, width: 0.1}
inputs:
  - {name: u1, values: [-2, -1, 0, 1, 2]}
  - {name: u2, values: [-2, -1, 0, 1, 2]}
sampling_time: 0.2
dynamics: {x1: u1, x2: u2}
disturbance: {x1: 0.02, x2: 0.02}
measurement_error: {x1: 0.1, x2: 0.08}
growth_bound: {}
target: [{x1: [2.4, 4], x2: [2.4, 4], where: "x1 + x2 >= 5.6 and (x1 - 4)**2 + (x2 - 4)**2 <= 2.6"}]
obstacles:
  - {x1: [1.9, 2.1], x2: [0, 1.6]}
  - {x1: [1.9, 2.1], x2: [2.6, 4]}
  - {where: "(x1 - 0.9)**2 + (x2 - 3)**2 <= 0.16"}

# The 3-D kinematic bicycle of the SCOTS examples on a coarse grid:
# 25 x 25 x 14 = 8,750 cells, 3 x 3 inputs, heading x3 not periodic
# ([-3.5, 3.5] as in SCOTS).  The sampling time is 0.8 instead of 0.3 so that
# one step at full speed moves two cells (on a coarse grid a shorter step never
# leaves its own cell's reachable box).  A small disturbance is added so that the
# growth bound's w term is exercised.
symctl: 1
name: bicycle-small
description: SCOTS kinematic bicycle, coarse grid for the test suite
kind: ode
states:
  - {name: x1, lower: 0, upper: 10, width: 0.4}
  - {name: x2, lower: 0, upper: 10, width: 0.4}
  - {name: x3, lower: -3.5, upper: 3.5, width: 0.5}
inputs:
  - {name: u1, lower: -1, upper: 1, points: 3}
  - {name: u2, lower: -1, upper: 1, points: 3}
sampling_time: 0.8
integration: {substeps: 10}
define:
  alpha: atan(tan(u2) / 2)
dynamics:
  x1: u1 * cos(alpha + x3) / cos(alpha)
  x2: u1 * sin(alpha + x3) / cos(alpha)
  x3: u1 * tan(u2)
disturbance: {x1: 0.01, x2: 0.01, x3: 0.005}
growth_bound:
  # |df1/dx3| = |u1 sin(alpha + x3)| / cos(alpha) <= |u1| sqrt(tan(u2)^2/4 + 1); same for f2
  x1: {x3: abs(u1) * sqrt(tan(u2)**2 / 4 + 1)}
  x2: {x3: abs(u1) * sqrt(tan(u2)**2 / 4 + 1)}
target:
  # SCOTS's [9, 9.5] x [0, 0.5] is smaller than one reachable box of this grid
  - {x1: [8, 10], x2: [0, 2]}
obstacles:
  - {x1: [3, 3.5], x2: [0, 7]}
  - {x1: [6, 6.5], x2: [3, 10]}

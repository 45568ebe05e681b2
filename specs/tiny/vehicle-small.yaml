# The paper's 4-D vehicle on a road (Section IV; /work/shared/notes/scenarios.md)
# on a deliberately coarse grid, for fast tests: 24 x 8 x 16 x 6 = 18,432 cells,
# 3 x 3 inputs.  x3 (heading) is periodic.  Made for the abstraction's
# soundness tests: on this coarse grid one step (tau = 0.1, as in the paper)
# never leaves the reachable box of its own cell, so nothing outside the target
# is winning.
symctl: 1
name: vehicle-small
description: paper vehicle on a road (4-D), coarse grid for the test suite
kind: ode
states:
  - {name: x1, lower: 0, upper: 60, cells: 24}
  - {name: x2, lower: 0, upper: 8, cells: 8}
  - {name: x3, lower: -pi, upper: pi, cells: 16, periodic: true}
  - {name: x4, lower: 0, upper: 18, cells: 6}
inputs:
  - {name: u1, lower: -6, upper: 4, points: 3}
  - {name: u2, lower: -0.5, upper: 0.5, points: 3}
sampling_time: 0.1
integration: {substeps: 10}
define:
  alpha: atan(tan(u2) / 2)
  beta: 1 / cos(alpha)
dynamics:
  x1: x4 * cos(alpha + x3) * beta
  x2: x4 * sin(alpha + x3) * beta
  x3: x4 * tan(u2)
  x4: u1
disturbance: {x3: 0.01, x4: 0.1}
growth_bound:
  # |df1/dx3| = x4 |sin(alpha + x3)| beta <= 19 beta   (x4 <= 18 on the domain;
  #             19 leaves room for the speed reached within one period)
  # |df1/dx4| = |cos(alpha + x3)| beta <= beta; the same for f2
  # |df3/dx4| = |tan(u2)|
  x1: {x3: 19 * sqrt(tan(u2)**2 / 4 + 1), x4: sqrt(tan(u2)**2 / 4 + 1)}
  x2: {x3: 19 * sqrt(tan(u2)**2 / 4 + 1), x4: sqrt(tan(u2)**2 / 4 + 1)}
  x3: {x4: abs(tan(u2))}
target:
  - {x1: [55, 60], x2: [0, 4], x3: R, x4: [0, 18]}
# running cost tau^2 + u2^2 + distance to the nearest lane centre line
# (right lane x2 = 2 heading within 7pi/16 of east, left lane x2 = 6 heading
# within 7pi/16 of west)
cost: "0.01 + u2**2 + min(hypot(x2 - 2, max(abs(x3) - 7*pi/16, 0)), hypot(x2 - 6, max(9*pi/16 - abs(x3), 0)))"

# Test spec: SCOTS v0.2's vehicle-in-a-maze example with SCOTS's own inputs:
# its input grid [-1, 1] with eta = 0.3 gives the points -0.9, -0.6, ..., 0.9
# (SCOTS places grid points on integer multiples of eta), 7 x 7 = 49 inputs.
# SCOTS's state grid (cell centres at 0, 0.2, ..., 10 and 35 heading cells):
# 51 x 51 x 35 = 91,035 cells, tau = 0.3, RK4 with 10 substeps.  The same
# model as specs/bench/vehicle3d.yaml, whose inputs are 7 points over [-1, 1].
symctl: 1
name: scots-vehicle
description: SCOTS vehicle maze (3-D bicycle), SCOTS's grid and inputs
kind: ode
states:
  - {name: x1, lower: -0.1, upper: 10.1, width: 0.2}
  - {name: x2, lower: -0.1, upper: 10.1, width: 0.2}
  - {name: x3, lower: -3.5, upper: 3.5, width: 0.2}
inputs:
  - {name: u1, values: [-0.9, -0.6, -0.3, 0, 0.3, 0.6, 0.9]}
  - {name: u2, values: [-0.9, -0.6, -0.3, 0, 0.3, 0.6, 0.9]}
sampling_time: 0.3
integration: {substeps: 10}
define:
  alpha: atan(tan(u2) / 2)
dynamics:
  x1: u1 * cos(alpha + x3) / cos(alpha)
  x2: u1 * sin(alpha + x3) / cos(alpha)
  x3: u1 * tan(u2)
growth_bound:
  x1: {x3: abs(u1) * sqrt(tan(u2)**2 / 4 + 1)}
  x2: {x3: abs(u1) * sqrt(tan(u2)**2 / 4 + 1)}
target:
  - {x1: [9, 9.5], x2: [0, 0.5]}
obstacles:
  - {x1: [1, 1.2], x2: [0, 9]}
  - {x1: [2.2, 2.4], x2: [0, 5]}
  - {x1: [2.2, 2.4], x2: [6, 10]}
  - {x1: [3.4, 3.6], x2: [0, 9]}
  - {x1: [4.6, 4.8], x2: [1, 10]}
  - {x1: [5.8, 6], x2: [0, 6]}
  - {x1: [5.8, 6], x2: [7, 10]}
  - {x1: [7, 7.2], x2: [1, 10]}
  - {x1: [8.2, 8.4], x2: [0, 8.5]}
  - {x1: [8.4, 9.3], x2: [8.3, 8.5]}
  - {x1: [9.3, 10], x2: [7.1, 7.3]}
  - {x1: [8.4, 9.3], x2: [5.9, 6.1]}
  - {x1: [9.3, 10], x2: [4.7, 4.9]}
  - {x1: [8.4, 9.3], x2: [3.5, 3.7]}
  - {x1: [9.3, 10], x2: [2.3, 2.5]}

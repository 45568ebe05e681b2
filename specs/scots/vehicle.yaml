# SCOTS v0.2's vehicle in a maze (examples/vehicle/vehicle.cc), the same
# problem as the C++ example:
# * grid: SCOTS's grid points are the multiples of eta = 0.2 from 0 to 10
#   (x1, x2) and from -3.4 to 3.4 (x3); a cell is a point +- eta/2, so the
#   domain is [-0.1, 10.1]^2 x [-3.5, 3.5]: 51 x 51 x 35 = 91,035 cells;
# * inputs: SCOTS's input grid of width 0.3 in [-1, 1]: -0.9, -0.6, ..., 0.9
#   for both (7 x 7 = 49 inputs);
# * tau = 0.3, RK4 with 10 substeps;
# * obstacles: the 15 walls of the example; SCOTS marks the cells whose centre
#   lies within the wall +- (eta/2 + 1e-10), i.e. the cells that meet the
#   closed wall: symctl's outer approximation;
# * target: the cells inside [9, 9.5] x [0, 0.5] (140 cells);
# * growth bound: computed from the dynamics (auto).  It equals the example's
#   hand formula |u1| sqrt(tan(u2)^2/4 + 1) in the x1, x2 rows of the x3
#   column (the enclosure does not matter: the x3 range of the domain is
#   wider than 2 pi).
# SCOTS's winning domain: 48,018 cells besides the 140 targets.
symctl: 1
name: scots-vehicle
description: SCOTS v0.2 vehicle in a maze (examples/vehicle), SCOTS's grid, inputs and sets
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
growth_bound: auto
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

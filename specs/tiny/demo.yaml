# `make demo`: the 3-D kinematic bicycle of the SCOTS vehicle-in-a-maze example
# (specs/bench/vehicle3d.yaml: same dynamics, inputs, tau and growth bound) in
# a smaller maze: a 6 m x 6 m room with two walls, on SCOTS's resolution
# (width 0.2): 30 x 30 x 35 = 31,500 cells, 7 x 7 = 49 inputs.
# The car starts anywhere (e.g. at (0.6, 0.6, 0), bottom left), must get
# around the two walls -- up through the gap at the top of the first wall,
# down through the gap at the bottom of the second -- into the bottom-right
# corner [5.2, 6] x [0, 0.8].  Synthesis takes about a second.
symctl: 1
name: demo
description: SCOTS bicycle in a small two-wall maze (the `make demo` example)
kind: ode
states:
  - {name: x1, lower: 0, upper: 6, width: 0.2}
  - {name: x2, lower: 0, upper: 6, width: 0.2}
  - {name: x3, lower: -3.5, upper: 3.5, width: 0.2}   # not periodic, as in SCOTS
inputs:
  - {name: u1, lower: -1, upper: 1, points: 7}         # speed
  - {name: u2, lower: -1, upper: 1, points: 7}         # steering angle
sampling_time: 0.3
integration: {substeps: 10}
define:
  alpha: atan(tan(u2) / 2)
dynamics:
  x1: u1 * cos(alpha + x3) / cos(alpha)
  x2: u1 * sin(alpha + x3) / cos(alpha)
  x3: u1 * tan(u2)
growth_bound:
  # |df1/dx3| = |u1 sin(alpha + x3)| / cos(alpha) <= |u1| sqrt(tan(u2)^2/4 + 1); same for f2
  x1: {x3: abs(u1) * sqrt(tan(u2)**2 / 4 + 1)}
  x2: {x3: abs(u1) * sqrt(tan(u2)**2 / 4 + 1)}
target:
  - {x1: [5.2, 6], x2: [0, 0.8]}
obstacles:
  - {x1: [1.8, 2.2], x2: [0, 4.2]}     # wall 1, gap above x2 = 4.2
  - {x1: [3.8, 4.2], x2: [1.8, 6]}     # wall 2, gap below x2 = 1.8

# Multi-UAV firefighting (paper Sec. V): the return-to-base controller of
# UAV2 in the two-UAV scenario (specs/mission/firefighting.yaml).  UAV2 starts
# from and lands on its own pad (-0.05, -0.05, 0.05); the teammate's pad is
# (0.05, 0.05, 0.05), 0.141 m away (the pads' distance).
#
# The target is the hover box above the pad, on the side away from the
# teammate's pad: [-0.15, -0.05] x [-0.15, -0.05] x [0, 0.15] (2 x 2 x 3 cells, the
# pad at its inner corner).  Every point of the box, and of the straight
# descent from it onto the pad that the waypoint manager flies, is at least
# the pads' distance from the teammate's pad: a UAV coming home never comes
# closer to a parked teammate than the pads are to each other.  (The shared
# A_hover of base.yaml holds both pads: a UAV steered into it may stop right
# above the teammate.)  2-cell bands are reachable for sure with this input
# set (see a1.yaml), so the box is.
#
# Everything else (model, grid, inputs, obstacles, cost) is that of a1.yaml,
# so the controller shares its abstraction with the other UAV controllers.
symctl: 1
name: uav-base2
description: >-
  Paper Sec. V: kinematic UAV x' = u + w in [-0.2, 1.8]^3, reach the hover box
  above UAV2's pad (-0.05, -0.05, 0.05) avoiding the hill H0 and the fires H1..H4.
kind: ode
states:
  - {name: x, lower: -0.2, upper: 1.8, width: 0.05}    # north [m]
  - {name: y, lower: -0.2, upper: 1.8, width: 0.05}    # east [m]
  - {name: z, lower: -0.2, upper: 1.8, width: 0.05}    # up [m]
inputs:
  - {name: vx, values: [-0.15, -0.05, 0, 0.05, 0.15]}
  - {name: vy, values: [-0.15, -0.05, 0, 0.05, 0.15]}
  - {name: vz, values: [-0.15, -0.05, 0, 0.05, 0.15]}
sampling_time: 0.5
integration: {substeps: 1}      # f = u is constant: one RK4 step is exact
dynamics:
  x: vx
  y: vy
  z: vz
disturbance: {x: 0.01, y: 0.01, z: 0.01}
growth_bound: {}                # L = 0
target:                         # 2 x 2 x 3 = 12 cells
  - {x: [-0.15, -0.05], y: [-0.15, -0.05], z: [0, 0.15]}
obstacles:
  - {x: [0.91, 1.8], y: [1.53, 1.8], z: [-0.2, 0.9]}        # H0, hill
  - {x: [-0.05, 0.15], y: [1.4, 1.6], z: [-0.1, 0.05]}      # H1 = A1 - (0, 0, 0.25)
  - {x: [0.5, 0.7], y: [0.7, 0.9], z: [-0.05, 0.1]}         # H2 = A2 - (0, 0, 0.25)
  - {x: [1.26, 1.46], y: [1.16, 1.36], z: [0.88, 1.03]}     # H3 = A3 - (0, 0, 0.25)
  - {x: [1.3, 1.5], y: [0.1, 0.3], z: [0.05, 0.2]}          # H4 = A4 - (0, 0, 0.25)
cost: 0.5 * (1 + 0.1 * (vx**2 + vy**2 + vz**2) / 0.15**2)

# The paper's UAV (Section V) as the usual kinematic model of a
# position-controlled quadrotor, xdot = u + w with velocity inputs, on a coarse
# grid of the mission area [-0.2, 1.8]^3: 20^3 = 8,000 cells, 27 inputs.
# One step at |v| = 0.5 moves 1.5 cells (so that a step can leave its own
# cell); pz has no disturbance, so at vz = 0 its reachable boxes end exactly
# on cell faces (the touching case).
symctl: 1
name: uav-small
description: kinematic UAV in the firefighting mission area, coarse grid for the test suite
kind: ode
states:
  - {name: px, lower: -0.2, upper: 1.8, cells: 20}
  - {name: py, lower: -0.2, upper: 1.8, cells: 20}
  - {name: pz, lower: -0.2, upper: 1.8, cells: 20}
inputs:
  - {name: vx, values: [-0.5, 0, 0.5]}
  - {name: vy, values: [-0.5, 0, 0.5]}
  - {name: vz, values: [-0.5, 0, 0.5]}
sampling_time: 0.3
integration: {substeps: 4}
dynamics:
  px: vx
  py: vy
  pz: vz
disturbance: {px: 0.02, py: 0.02}
growth_bound: {}
target:
  # the base area, enlarged to 4 x 4 x 4 cells (A_hover is thinner than one
  # reachable box of this grid)
  - {px: [-0.2, 0.2], py: [-0.2, 0.2], pz: [-0.2, 0.2]}
obstacles:
  - {px: [0.91, 1.8], py: [1.53, 1.8], pz: [-0.2, 0.9]}  # the hill H0

# A small safety game for the tests and the smoke runs: SCOTS's boost DC-DC
# converter (specs/scots/dcdc.yaml) on an 80 x 80 grid over the same domain,
# with a disturbance, a measurement error and an obstacle in the safe set.
symctl: 1
name: dcdc-small
description: boost DC-DC converter, stay in the safe set (80 x 80 cells, disturbance, measurement error)
kind: ode
objective: safety
states:
  - {name: x1, lower: 1.15, upper: 1.55, cells: 80}
  - {name: x2, lower: 5.45, upper: 5.85, cells: 80}
inputs:
  - {name: u, values: [1, 2]}
sampling_time: 0.5
integration: {substeps: 5}
define:
  s: u - 1
dynamics:
  x1: (1 - s)*(-0.05/3*x1 + 1/3) + s*(-(1/3)*(0.05 + 0.005/1.005)*x1 - (1/3)/(5*1.005)*x2 + 1/3)
  x2: (1 - s)*(-1/(70*1.005)*x2) + s*((1/70)*5/1.005*x1 - (1/70)/1.005*x2)
disturbance: {x1: 0.0002, x2: 0.0002}
measurement_error: {x1: 0.0002, x2: 0.0002}
growth_bound: auto
safe:
  - {x1: [1.16, 1.54], x2: [5.46, 5.84]}
obstacles:
  - {x1: [1.3, 1.33], x2: [5.6, 5.63]}

# SCOTS v0.2's aircraft landing manoeuvre (examples/aircraft/aircraft.cc; a
# DC-9 in the final approach, after Reissig, Weber and Rungger, IEEE TAC 2017),
# the same problem as the C++ example.
#
# State: speed v [m/s] (SCOTS's x0), flight-path angle gam [rad] (x1), altitude
# h [m] (x2); inputs: thrust T [N] in {0, 32000}, angle of attack a [rad] in
# {0, 1.125, ..., 7.875} degrees.
#
#   v'   = (T cos(a) - (2.7 + 3.08 c^2) v^2 - m g sin(gam)) / m,    c = 1.25 + 4.2 a
#   gam' = (T sin(a) + 68.6 c v^2 - m g cos(gam)) / (m v),           m = 60000, g = 9.81
#   h'   = v sin(gam)
#
# * grid, by SCOTS's rule (grid points are integer multiples of eta; a cell is
#   a point +- eta/2): eta = (25/362, 3 pi/180/66, 56/334) gives the points
#     v:   840 eta0 .. 1201 eta0  (58.011 .. 82.942)   362 cells
#     gam: -66 eta1 .. 0           (-3 deg .. 0)       67 cells
#     h:   0 .. 334 eta2           (0 .. 56)           335 cells
#   = 8,125,090 cells;
# * inputs: [0, 32000] with eta 32000 and [0, 8 deg] with eta 9/8 deg: 2 x 8 =
#   16 inputs;
# * tau = 0.25, RK4 with 5 substeps;
# * measurement error z = (0.0125, 0.0025 deg, 0.05) (SCOTS's
#   set_measurement_error_bound): initial radius eta/2 + z, successor boxes
#   inflated by z, the target shrunk by z;
# * growth bound: r' = L(u) r + w with SCOTS's input disturbance w = (0.108,
#   0.002, 0) (symctl's disturbance enters the same equation) and L computed
#   from the dynamics (auto: interval bounds of the Jacobian over an a-priori
#   enclosure of the solutions).  SCOTS's radius_post hard-codes an L derived
#   with a computer-algebra system, which is not a valid bound: its entry
#   dgam'/dv = 0.002933 + 0.004802 a lies below 68.6 c/m + g cos(gam)/v^2 -
#   T sin(a)/(m v^2), which reaches 0.00435 at the lowest speed with T = 0,
#   a = 0, and sampled trajectories leave its radius in gam by up to 2 %
#   (tests/test_scots.py).  With SCOTS's L instead (bench/scots_files.py,
#   AIRCRAFT_SCOTS_L) symctl reproduces SCOTS's transitions and, with SCOTS's
#   target cells, its winning set, cell by cell (docs/specs.md);
# * target: the cells whose box inflated by z lies in [63, 75] x [-3 deg, 0] x
#   [0, 2.5] and on which the sink rate v sin(gam) >= -0.91 holds everywhere
#   (interval arithmetic over the inflated cell).  SCOTS tests instead its
#   hand-written bound v sin(gam) - eta0/2 - z0 - (v + eta0/2 + z0)(eta1/2 - z1)
#   >= -0.91 at the cell centre; docs/specs.md explains every cell in which the
#   two differ.
# SCOTS's winning domain: 2,135,056 cells (targets not counted), from
# 4,689,263,004 transitions; this spec's, sound: 2,115,581 (targets not
# counted), from 4,841,879,532 transitions.  docs/specs.md explains every
# cell in which they differ.
symctl: 1
name: scots-aircraft
description: >-
  SCOTS v0.2 aircraft landing (examples/aircraft): its grid, inputs, dynamics,
  measurement error and input disturbance, a sound growth bound; reach [63,
  75] x [-3 deg, 0] x [0, 2.5] with a sink rate v sin(gam) >= -0.91.
kind: ode
states:
  - {name: v, lower: 839.5*25/362, upper: 1201.5*25/362, cells: 362}
  - {name: gam, lower: -66.5*3*pi/180/66, upper: 0.5*3*pi/180/66, cells: 67}
  - {name: h, lower: -0.5*56/334, upper: 334.5*56/334, cells: 335}
inputs:
  - {name: T, values: [0, 32000]}
  - {name: a, values: [0, 1.125*pi/180, 2.25*pi/180, 3.375*pi/180, 4.5*pi/180,
                       5.625*pi/180, 6.75*pi/180, 7.875*pi/180]}
sampling_time: 0.25
integration: {substeps: 5}
define:
  c: 1.25 + 4.2*a
dynamics:
  v: (T*cos(a) - (2.7 + 3.08*c**2)*v**2 - 60000*9.81*sin(gam)) / 60000
  gam: (T*sin(a) + 68.6*c*v**2 - 60000*9.81*cos(gam)) / (60000*v)
  h: v*sin(gam)
disturbance: {v: 0.108, gam: 0.002, h: 0}
measurement_error: {v: 0.0125, gam: 0.0025*pi/180, h: 0.05}
growth_bound: auto
target:
  - {v: [63, 75], gam: [-3*pi/180, 0], h: [0, 2.5], where: "v*sin(gam) >= -0.91"}

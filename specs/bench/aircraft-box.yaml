# Benchmark: the aircraft landing manoeuvre of SCOTS v0.2 (examples/aircraft/aircraft.cc,
# a DC-9 in the final approach, after Reissig, Weber and Rungger, IEEE TAC 2017) on
# SCOTS's grid, WITHOUT SCOTS's measurement error z and WITHOUT its sink-rate bound
# on the target (the hand-written "x0 sin(x1) >= -0.91"): the target is the box only.
#
# State: speed v [m/s], flight-path angle gam [rad], altitude h [m]; inputs: thrust
# T [N] in {0, 32000}, angle of attack a [rad] in {0, 1.125, ..., 7.875} degrees.
#
#   v'   = (T cos(a) - (2.7 + 3.08 c^2) v^2 - m g sin(gam)) / m,    c = 1.25 + 4.2 a
#   gam' = (T sin(a) + 68.6 c v^2 - m g cos(gam)) / (m v),           m = 60000, g = 9.81
#   h'   = v sin(gam)
#
# Grid, by SCOTS's rule (grid points are integer multiples of eta; cells are
# point +- eta/2): eta = (25/362, 3 pi/180/66, 56/334) gives the points
#   v:   840 eta0 .. 1201 eta0  (58.011 .. 82.942)   362 cells
#   gam: -66 eta1 .. 0           (-3 deg .. 0)       67 cells
#   h:   0 .. 334 eta2           (0 .. 56)           335 cells
# = 8,125,090 cells.  Inputs: [0, 32000] with eta 32000 and [0, 8 deg] with eta
# 9/8 deg give 2 x 8 = 16 inputs.  tau = 0.25, RK4 with 5 substeps, L(u) and the
# input disturbance w = (0.108, 0.002, 0) of radius_post.  (symctl bounds the
# growth-bound ODE r' = L r + w by an upper-bounding matrix exponential where SCOTS
# integrates it with RK4, and adds an RK4 truncation estimate to the radius.)
#
# f does not read h, so the successor boxes come in 362 x 67 classes per input.
# 2,236,171,426 transitions; see bench/README.md for the solver benchmark.
symctl: 1
name: bench-aircraft-box
description: >-
  SCOTS v0.2 aircraft landing (its grid, inputs, dynamics, L(u) and input
  disturbance) without the measurement error and without the sink-rate bound:
  reach [63, 75] x [-3 deg, 0] x [0, 2.5].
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
growth_bound:
  # SCOTS's radius_post (computed there with mupad/mathematica); L[i][2] = 0.
  v: {v: -0.00191867*(2.7 + 3.08*c**2), gam: 9.81}
  gam: {v: 0.002933 + 0.004802*a, gam: 0.003623}
  h: {v: 0.07483, gam: 83.22}
target:
  - {v: [63, 75], gam: [-3*pi/180, 0], h: [0, 2.5]}

# SCOTS v0.2's boost DC-DC converter (examples/dcdc/dcdc.cc), the same problem
# as the C++ example: a safety (invariance) game.
# * state: inductor current x1 and capacitor voltage x2 (per-unit);
# * grid: SCOTS's grid points are the multiples of eta = 2/4000 = 0.0005 that
#   lie in [1.15, 1.55] x [5.45, 5.85] with SCOTS's rounding: 2301*eta = 1.1505
#   .. 3100*eta = 1.55 (800 points) and 10901*eta = 5.4505 .. 11699*eta =
#   5.8495 (799 points); a cell is a point +- eta/2, so the domain is
#   [2300.5, 3100.5]*eta x [10900.5, 11699.5]*eta: 800 x 799 = 639,200 cells;
# * inputs: the switch, mode 1 (open) or 2 (closed), SCOTS's input grid {1, 2};
#   the dynamics are affine in each mode, written as the combination
#   (1 - s)*f_1 + s*f_2 with s = u - 1 (exactly f_1 at u = 1, f_2 at u = 2);
# * tau = 0.5, RK4 with 5 substeps (for the state and, in SCOTS, for the
#   growth bound);
# * growth bound: computed from the dynamics (auto).  The Jacobian is constant
#   per mode, so L(u) is the matrix of SCOTS's radius_post, A_1 = diag(-rl/xl,
#   -1/(xc (ro + rc))) and A_2 with |off-diagonal| entries (to within 1e-15,
#   rounded upwards); symctl bounds r' = L r by an upper-bounding matrix
#   exponential where SCOTS integrates it by RK4;
# * safe set: the cells inside [1.15, 1.55] x [5.45, 5.85] (799 x 799 =
#   638,401 cells: the last column of x1 cells reaches 1.55025).
# SCOTS's winning domain (solve_invariance_game): 593,089 cells.
symctl: 1
name: scots-dcdc
description: SCOTS v0.2 boost DC-DC converter (examples/dcdc), stay in the safe set forever
kind: ode
objective: safety
states:
  - {name: x1, lower: 2300.5/2000, upper: 3100.5/2000, cells: 800}
  - {name: x2, lower: 10900.5/2000, upper: 11699.5/2000, cells: 799}
inputs:
  - {name: u, values: [1, 2]}
sampling_time: 0.5
integration: {substeps: 5}
define:
  xc: 70
  xl: 3
  rc: 0.005
  rl: 0.05
  ro: 1
  vs: 1
  s: u - 1
dynamics:
  x1: (1 - s)*(-rl/xl*x1 + vs/xl) + s*(-(1/xl)*(rl + ro*rc/(ro + rc))*x1 - (1/xl)*ro/(5*(ro + rc))*x2 + vs/xl)
  x2: (1 - s)*(-1/(xc*(ro + rc))*x2) + s*((1/xc)*5*ro/(ro + rc)*x1 - (1/xc)*(1/(ro + rc))*x2)
growth_bound: auto
safe:
  - {x1: [1.15, 1.55], x2: [5.45, 5.85]}

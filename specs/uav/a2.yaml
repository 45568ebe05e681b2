# Multi-UAV firefighting (paper Sec. V, Table I): the controller that flies a
# UAV to A2 = (0.6, 0.8, 0.2) + A_hover.
# One spec per target (a1, a2, a3, a4, base); they differ only in `name`,
# `description` and `target`, so all five controllers share one abstraction.
#
# Model (not given in the paper; the usual one for position-controlled
# quadrotors): kinematic, velocity inputs, x' = u + w, |w_i| <= 0.01 m/s.
# Grid: X0 = [-0.2, 1.8]^3, width 0.05 -> 40^3 = 64,000 cells.  With lower
# bound -0.2 and width 0.05 every face of A1, A2, A4, A_hover and of the fires
# H1, H2, H4 lies on a cell face (the inner approximation loses nothing);
# A3's faces (1.26, 1.16, 1.13, ...) cannot be aligned with the others on any
# grid coarser than 0.01, so A3 keeps 3 x 3 x 2 inner cells.
# Inputs: per axis the velocities {-0.15, -0.05, 0, 0.05, 0.15} m/s, 5^3 = 125
# inputs.  With tau = 0.5 s they move the UAV by 0, +-0.5 or +-1.5 cells per
# step.  Why odd half cells: the successor box has radius
# 0.025 + tau*0.01 = 0.03 > half a cell, so a move by a whole number of cells
# gives a box that meets 3 cells per axis (the cell it aims at and both
# neighbours), a move by an odd number of half cells one that meets exactly 2.
# With +-0.5 and +-1.5 the UAV can hold a 2-cell band ({a, a+1}: from a use
# +0.5, from a+1 use -0.5) and shift it by one cell per step for sure (from a
# +1.5, from a+1 +0.5 -> {a+1, a+2}); so it reaches every target, A3's 2-cell
# altitude band included.  (With whole-cell moves only, the 3-cell boxes never
# fit into A3's 2 cells; with half-cell moves of +-0.5 only, a band never
# advances for sure.)  0 (hover) is kept, it gives 3-cell boxes.
# Growth bound: f = u does not depend on x, so L = 0 (the box only grows by
# the disturbance: r(tau) = r0 + tau*w).
# Running cost: time plus a small energy term, tau*(1 + 0.1*|u|^2/0.15^2):
# 0.5 s per step, at most 0.65 per step (all axes at 0.15 m/s); the energy term
# breaks the many ties of a pure step count in favour of slower, straighter
# moves.  The value is thus a worst-case flight time in seconds (+ <= 30 %).
# Obstacles: the hill H0 and the fires H_i = A_i - (0, 0, 0.25) of Table I
# (outer approximation: cells touching them are forbidden too).
symctl: 1
name: uav-a2
description: >-
  Paper Sec. V: kinematic UAV x' = u + w in [-0.2, 1.8]^3, reach A2
  avoiding the hill H0 and the fires H1..H4.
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
target:                         # 4 x 4 x 3 = 48 cells
  - {x: [0.5, 0.7], y: [0.7, 0.9], z: [0.2, 0.35]}
obstacles:
  - {x: [0.91, 1.8], y: [1.53, 1.8], z: [-0.2, 0.9]}        # H0, hill
  - {x: [-0.05, 0.15], y: [1.4, 1.6], z: [-0.1, 0.05]}      # H1 = A1 - (0, 0, 0.25)
  - {x: [0.5, 0.7], y: [0.7, 0.9], z: [-0.05, 0.1]}         # H2 = A2 - (0, 0, 0.25)
  - {x: [1.26, 1.46], y: [1.16, 1.36], z: [0.88, 1.03]}     # H3 = A3 - (0, 0, 0.25)
  - {x: [1.3, 1.5], y: [0.1, 0.3], z: [0.05, 0.2]}          # H4 = A4 - (0, 0, 0.25)
cost: 0.5 * (1 + 0.1 * (vx**2 + vy**2 + vz**2) / 0.15**2)

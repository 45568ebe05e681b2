# The vehicle of Section IV (specs/vehicle.yaml) on a reduced grid, for tests:
# the same model (dynamics, inputs, tau, disturbance, growth bound, target and
# cost) on 60 x 10 x 16 x 54 = 518,400 cells instead of 2,799,360.
#
#   x' = f(x, u) + w,  f = (x4 cos(alpha + x3) beta, x4 sin(alpha + x3) beta, x4 tan(u2), u1),
#   alpha = atan(tan(u2)/2), beta = 1/cos(alpha),  |w3| <= 0.01, |w4| <= 0.1,
#   position (x1, x2) [m], heading x3 [rad], speed x4 [m/s], acceleration u1,
#   steering angle u2; 6 x 9 = 54 inputs as in specs/vehicle.yaml.
#
# Cell faces lie where the full grid has them: x1 at 20, 40, 55 (width 1),
# x2 at 4 (width 0.8, which also puts cell centres on the lane centre lines
# x2 = 2 and 6), x4 at 12 (width 1/3).  x3 has 16 cells (22.5 degrees),
# centred on the headings 0 and pi.
#
# Why not coarser (the goal was 50k-150k cells): the abstraction stays useful
# only while (i) x4 cells are narrower than the speed change of one step at
# full throttle, tau*4 = 0.4 > width + 2*tau*0.1, so that a speed cell can be
# left for sure (x4 width <= 0.38; with 0.5 or 1 the winning domain collapses
# to 13-16 % and no natural start state wins), (ii) x1 cells are narrower
# than the distance of one step minus the growth of the box (x1 width 1.25 or
# more, x2 width 4/3, or 12 heading cells: < 8 % winning, no start state
# wins).  See docs/specs.md for the measurements.
symctl: 1
name: vehicle-reduced
description: >-
  Reduced grid of specs/vehicle.yaml (for tests). Paper Sec. IV: 4-D
  vehicle on a two-lane road [0,60] x [0,8], reach
  [55,60] x [0,4] with the lane-keeping running cost (tau^2 + u2^2 + distance
  to the lane centre lines).
kind: ode
states:
  - {name: x1, lower: 0, upper: 60, width: 1}              # 60 cells
  - {name: x2, lower: 0, upper: 8, width: 0.8}             # 10 cells
  - {name: x3, lower: -pi - pi/16, upper: pi - pi/16, cells: 16, periodic: true}  # 22.5 deg
  - {name: x4, lower: 0, upper: 18, width: 1/3}            # 54 cells
inputs:
  # 6 x 9 = 54 inputs; u1 = 0 and u2 = 0 are included.  The order matters for
  # Alg. 1 only: TRYFINDALTERNATIVE takes the first valid input in index order
  # (u1 major, u2 minor), so the stopgap prefers full braking, then straight
  # ahead, then gentle steering.  (Synthesis breaks exact ties by this order.)
  - {name: u1, values: [-6, -4, -2, 0, 2, 4]}
  - {name: u2, values: [0, -0.125, 0.125, -0.25, 0.25, -0.375, 0.375, -0.5, 0.5]}
sampling_time: 0.1
integration: {substeps: 10}
define:
  alpha: atan(tan(u2) / 2)
  beta: 1 / cos(alpha)                      # = sqrt(1 + tan(u2)^2 / 4)
  # --- running cost: distance to the lane centre lines M (only x2 and x3 enter:
  # M spans all of x1 and x4).  Angular distance of x3 to the heading interval
  # of a lane = max(0, |x3 - centre| (mod 2 pi, in [0, pi]) - 7 pi/16).
  dth_right: max(0, abs(mod(x3 + pi, 2*pi) - pi) - 7*pi/16)   # centre 0
  dth_left: max(0, abs(mod(x3, 2*pi) - pi) - 7*pi/16)         # centre pi
  d_right: sqrt((x2 - 2)**2 + dth_right**2)
  d_left: sqrt((x2 - 6)**2 + dth_left**2)
dynamics:
  x1: x4 * cos(alpha + x3) * beta
  x2: x4 * sin(alpha + x3) * beta
  x3: x4 * tan(u2)
  x4: u1
disturbance: {x3: 0.01, x4: 0.1}
growth_bound:
  # L(u) bounds the Jacobian of f over the domain (diagonal entries: sup of
  # df_i/dx_i; off-diagonal: sup of |df_i/dx_j|).  f reads x3 and x4 only, and
  # no f_i reads its own x_i, so the diagonal is 0 and only these entries remain:
  #   df1/dx3 = -x4 sin(alpha + x3) beta   -> |.| <= x4max * beta
  #   df1/dx4 =  cos(alpha + x3) beta      -> |.| <= beta
  #   df2/dx3 =  x4 cos(alpha + x3) beta   -> |.| <= x4max * beta
  #   df2/dx4 =  sin(alpha + x3) beta      -> |.| <= beta
  #   df3/dx4 =  tan(u2)                   -> |.| =  |tan(u2)|
  #   f4 = u1 does not depend on x.
  # x4max: the solutions that start in the domain stay below 18 + tau*(4 + 0.1)
  # = 18.41 during one sampling period (and those that exceed 18 leave the
  # domain, i.e. their transition fails anyway); 18.5 is used.
  # beta = 1/cos(atan(tan(u2)/2)) = sqrt(1 + tan(u2)^2/4) <= 1.07 on [-0.5, 0.5].
  x1: {x3: 18.5 * beta, x4: beta}
  x2: {x3: 18.5 * beta, x4: beta}
  x3: {x4: abs(tan(u2))}
target:
  - {x1: [55, 60], x2: [0, 4], x3: R, x4: [0, 18]}
# g(x, y, u) = tau^2 + u2^2 + min_{m in M} ||x - m||_2   (tau = 0.1)
cost: 0.1**2 + u2**2 + min(d_right, d_left)

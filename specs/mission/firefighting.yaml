# The two-UAV firefighting mission of Section V (Table I, Figs. 7 and 8):
# two homogeneous UAVs, no communication, one controller per target
# (make uav-controllers builds them from specs/uav/).  Run it with
#   symctl mission-run specs/mission/firefighting.yaml -o artifacts/mission
controllers:                      # paths relative to the repository root
  A1: artifacts/uav-a1.h5
  A2: artifacts/uav-a2.h5
  A3: artifacts/uav-a3.h5
  A4: artifacts/uav-a4.h5
  base1: artifacts/uav-base1.h5   # UAV1's return to base: the hover box above its pad
  base2: artifacts/uav-base2.h5   # UAV2's
targets: [A1, A2, A3, A4]         # the fires (water release areas)
initial_plan: [A4, A3, A1, A2]   # the paper's pre-computed single-UAV plan (Fig. 8a)
uavs:                             # the first has priority (the other yields)
  # start: the UAV's pad (it lands there again; the pads are 0.141 m apart);
  # base: its return-to-base controller
  - {name: UAV1, start: [0.05, 0.05, 0.05], takeoff: 45, base: base1}
  - {name: UAV2, start: [-0.05, -0.05, 0.05], takeoff: 128, base: base2}
dynamic_obstacle:                 # H_dyn, inserted into UAV1's controllers
  step: 208
  uav: UAV1
  box: {x: [0.22, 0.5], y: [0.55, 0.58], z: [0.5, 0.85]}
hold: 30                          # steps of hovering to release the water (and of the descent onto the pad)
steps: 800
seed: 1
observation: {noise: 0.02, drop: 0.1}   # position noise [m] (uniform) and dropout rate
kappa: 0.15

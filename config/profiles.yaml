# Per-speed assistance profiles [a1 %, b1 Nm, a2 %, b2 Nm, a3 %, b3 Nm]; looked up by
# linear interpolation on the estimated walking speed, held at the ends.
# Defaults sit in the middle of the paper's optimized ranges; PbBO sessions overwrite them.
profiles:
  - speed_mps: 0.6
    params: [16.0, 3.5, 38.0, 1.0, 64.0, -8.0]
  - speed_mps: 1.0
    params: [15.0, 5.0, 37.0, 1.5, 65.0, -9.5]
  - speed_mps: 1.4
    params: [14.0, 6.5, 36.0, 2.0, 66.0, -11.0]

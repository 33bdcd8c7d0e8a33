# A study day's conditions, as the paper compares them (5 min each; the analysis takes the
# steady state from the last 3). `exo protocol run --wearer NAME` runs them in this order.
speed_mps: 1.0            # the treadmill's speed, m/s (null: overground)
conditions:
  - {name: "No Exo", mode: none, duration_s: 300}             # the exo taken off
  - {name: "Assist Off", mode: transparent, duration_s: 300}  # worn, zero interaction torque
  - {name: "Assist On", mode: table, duration_s: 300}         # the wearer's own table

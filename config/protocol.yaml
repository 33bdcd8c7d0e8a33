# A study day's conditions, as the paper compares them: No Exo, Assist Off and Assist On at
# 0.6, 1.0 and 1.4 m/s, 5 min each (the analysis takes the steady state from the last 3), with
# 5 min breaks after every 15 min of walking. `exo protocol run --wearer NAME` walks them;
# `exo protocol run --wearer NAME --plan` prints the day first.
speeds_mps: [0.6, 1.0, 1.4]   # m/s: one block of every condition at each speed ([]: the one speed_mps; null there: overground)
speed_order: fixed            # the speed blocks: fixed (as listed) or randomized (per wearer)
condition_order: randomized   # within each block: fixed (as listed) or randomized (per wearer)
seed: 20261223                # randomized orders: mixed with the wearer's name, stored with each run (null: a new seed each run)
rest_s: 120                   # s of rest, counted down, between two conditions of a block (the exo off; time to take it off or on)
block_rest_s: 300             # s of rest, counted down, before each new speed block
conditions:
  - {name: "No Exo", mode: none, duration_s: 300}             # the exo taken off
  - {name: "Assist Off", mode: transparent, duration_s: 300}  # worn, zero interaction torque
  - {name: "Assist On", mode: table, duration_s: 300}         # the wearer's own table

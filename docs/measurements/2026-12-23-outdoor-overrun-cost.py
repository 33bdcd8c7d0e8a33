"""CPU cost per control tick of the cycle's overrun (both legs' update, the floor, the cycle it gives).

    python docs/measurements/2026-12-23-outdoor-overrun-cost.py

On a walker-like hip angle at 1 kHz; process time, so the machine's load matters little.
"""

import math
import time

from exo_daemon.gait.overrun import CycleOverrun, overrun_cycle

N = 200_000
ov = CycleOverrun(0.05, 2.5)
q = [0.05 + 0.35 * math.cos(2 * math.pi * k / 1100) for k in range(N)]
t0 = time.process_time()
for k in range(N):
    t = k * 0.001
    ov.update("left", t, q[k], 0.05)
    ov.update("right", t, q[(k + 550) % N], 0.05)
    overrun_cycle(1.1, ov.floor(t), 3.0)
cpu = time.process_time() - t0
t1 = time.process_time()
for k in range(N):
    t = k * 0.001
cpu0 = time.process_time() - t1
print(f"overrun per tick: {(cpu - cpu0) / N * 1e6:.2f} us (process time, {N} ticks)")

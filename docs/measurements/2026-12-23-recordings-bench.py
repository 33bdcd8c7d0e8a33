"""The laptop recorder's cost: 60 s of telemetry (200 samples/s in 33 ms batches) written, best of 3.

Usage: python docs/measurements/2026-12-23-recordings-bench.py
"""

import os
import tempfile
import time

from exo_protocol import wire
from exo_protocol.recording.recorder import Recorder

cols = wire.TELEMETRY_COLUMNS
best = []
size = 0
for _ in range(3):
    fd, p = tempfile.mkstemp(suffix=".mcap")
    os.close(fd)
    t0 = time.perf_counter()
    with Recorder(p, threaded=False, fsync=False) as rec:
        for k in range(0, 12000, 7):  # 60 s at 200 samples/s, 33 ms batches
            rows = [[0.005 * (k + i), 10.0, 1.1, 1.0] + [0.1] * 14 + [None, 0.3, -0.3] for i in range(7)]
            t = rows[-1][0]
            rec.record(wire.Telemetry(columns=cols, rows=rows, clock_t=t, clock_wall=1.7e9 + t), 1.7e9 + t + 0.004, t)
    best.append(time.perf_counter() - t0)
    size = os.path.getsize(p)
    os.remove(p)
print(f"60 s of telemetry (12,000 samples): best of 3 {min(best):.2f} s to record, {size / 1e6:.2f} MB")

"""CPU time per simulated tick of the outdoor bench: the ``test`` route, seed 1.

    PYTHONPATH=<tree>/daemon:<tree>/bench:<tree>/protocol python docs/measurements/2026-12-23-outdoor-cpu-probe.py

(PYTHONPATH picks the tree measured: a checkout of the commit before, or this one.)
"""

import time

import exo_daemon
from exo_bench.outdoor import walk_route
from exo_daemon.settings import load_exo_config

cfg = load_exo_config()
c0, w0 = time.process_time(), time.time()
cols, _, _ = walk_route(cfg, "test", 1)
cpu, wall = time.process_time() - c0, time.time() - w0
n = len(cols["t"])
print(exo_daemon.__file__, "ticks", n, f"cpu {cpu:.1f} s wall {wall:.1f} s cpu/tick {cpu / n * 1e6:.0f} us", flush=True)

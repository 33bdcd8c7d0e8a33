"""Assistance power over the gait cycle on the simulated exo, for each control.profile_positive.

    .venv/bin/python docs/measurements/2026-12-23-torque-sign-probe.py [seconds] [speed m/s] [seed]

Walks the treadmill with the default profile table, assisting; prints, per setting, the mean
power the exo puts into the hip, P = tau * qd (W; tau the strap's true torque, flexion +, qd the
hip velocity), over the assisted ticks after the first 4 s, and P at 20 % and 65 % of the cycle.
"""

import dataclasses
import sys

import numpy as np

from exo_daemon.assembly import build_daemon
from exo_daemon.control.observers import Recorder
from exo_daemon.control.table_file import load_profile_table
from exo_daemon.settings import load_exo_config
from exo_daemon.simulation.backend import SimulatedMotors
from exo_daemon.simulation.walker import Treadmill

seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
speed = float(sys.argv[2]) if len(sys.argv) > 2 else 1.0
seed = int(sys.argv[3]) if len(sys.argv) > 3 else 0
base = load_exo_config()
for positive in ("extension", "flexion"):
    cfg = dataclasses.replace(
        base,
        control=dataclasses.replace(base.control, profile_positive=positive),
        simulation=dataclasses.replace(base.simulation, seed=seed),
    )
    rec = Recorder()
    with build_daemon(cfg, load_profile_table(), SimulatedMotors(cfg, Treadmill(speed)), observers=[rec]) as dm:
        dm.loop.supervisor.request_assist()
        dm.loop.run(seconds)
    s = [x for x in rec.samples if x.t > 4.0 and x.state == "assist" and x.phase is not None]
    ph = np.array([x.phase for x in s])
    p = np.array([x.legs["left"].tau_true * x.legs["left"].qd for x in s])
    p_r = np.array([x.legs["right"].tau_true * x.legs["right"].qd for x in s])
    at20, at65 = (float(np.mean(p[np.abs(ph - c) < 2.0])) for c in (20.0, 65.0))
    print(
        f"{positive:>9}: mean power left {np.mean(p):+.2f} W, right {np.mean(p_r):+.2f} W; "
        f"left at 20 % {at20:+.2f} W, at 65 % {at65:+.2f} W ({len(s)} ticks)"
    )

"""Network benchmark: ``exo bench net`` prints its figures.

In one run, on the simulated exo in real time (1 kHz):
1. the daemon alone (no Zenoh) for ``--seconds``: deadline misses;
2. the daemon with its Zenoh node, a PbBO session with a simulated wearer and a telemetry
   subscriber (each in a process of its own, as the laptop is another machine), for
   ``--seconds``: deadline misses (and their ratio to 1.),
   telemetry samples delivered per second, and vote -> next trial applied on the daemon
   (median, p95) end to end over Zenoh on loopback.

``--cpu-split`` (default on >= 2 cores) keeps the daemon's process on CPU 0 and gives the
other cores to the laptop's processes and the simulated motors.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import zenoh

from exo_bench.local import free_port
from exo_bench.realtime_setup import add_realtime_arguments, laptop_side, other_cpus, place_motors
from exo_daemon.assembly import build_daemon
from exo_daemon.control.table_file import load_profile_table
from exo_daemon.network.node import DaemonNode
from exo_daemon.settings import ExoConfig, load_exo_config
from exo_daemon.simulation.backend import SimulatedMotors
from exo_daemon.simulation.walker import Treadmill
from exo_protocol import wire
from exo_protocol.arguments import device_id
from exo_protocol.config_loader import build, to_dict
from exo_protocol.zenoh_session import make_config

EXO = [sys.executable, "-m", "exo_protocol.cli"]  # the `exo` command of this interpreter


def alone(cfg, seconds: float, laptop_cpus: set[int] | None = None) -> dict:
    with build_daemon(cfg, load_profile_table(), SimulatedMotors(cfg, Treadmill(1.0), realtime=True)) as dm:
        place_motors(dm, laptop_cpus)
        dm.loop.supervisor.request_assist()
        st = dm.loop.run(seconds)
    return {"ticks": st.ticks, "misses": st.deadline_misses}


def watch(endpoint: str, device_id: str, seconds: float) -> None:
    """Child mode: count telemetry rows for ``seconds``, print ``{"rows_per_s": ...}``."""
    rows = [0]
    with zenoh.open(make_config(listen=[], connect=[endpoint])) as z:

        def count(sample: zenoh.Sample) -> None:
            msg = wire.decode(sample.payload.to_bytes(), wire.Telemetry)
            assert isinstance(msg, wire.Telemetry)
            rows[0] += len(msg.rows)

        sub = z.declare_subscriber(wire.keys(device_id).telemetry, count)  # held: dropping it would undeclare it
        print("watching", flush=True)
        time.sleep(1.0)
        t0, r0 = time.monotonic(), rows[0]
        time.sleep(max(seconds - 2.0, 1.0))
        print(json.dumps({"rows_per_s": (rows[0] - r0) / (time.monotonic() - t0)}), flush=True)
        sub.undeclare()


def with_session(cfg, seconds: float, tmp: Path, laptop_cpus: set[int] | None = None) -> dict:
    """The daemon in this process; the session service and a telemetry watcher in others (as on the laptop)."""
    endpoint = cfg.network.listen[0]
    timings = tmp / "timings.json"
    with build_daemon(cfg, load_profile_table(), SimulatedMotors(cfg, Treadmill(1.0), realtime=True)) as dm:
        place_motors(dm, laptop_cpus)
        place = laptop_side(laptop_cpus)

        node = DaemonNode(cfg, dm.loop, dm.profile, tmp / "profiles.yaml").start()
        dm.loop.supervisor.request_assist()
        # The telemetry watcher decodes every batch: in its own process, as a remote viewer
        # would be (in the daemon's it would hold the GIL the control thread needs).
        watch = [sys.executable, "-m", "exo_bench.network", "--watch", endpoint, "--device-id", cfg.device_id, "--seconds", str(seconds)]
        watcher = subprocess.Popen(watch, stdout=subprocess.PIPE, text=True, preexec_fn=place)
        assert watcher.stdout is not None
        if watcher.stdout.readline().strip() != "watching":
            raise RuntimeError("the telemetry watcher did not start")
        cmd = [*EXO, "session", "--store", str(tmp / "bench.db"), "run", "--add-wearer", "--wearer", "bench",
               "--simulated-wearer", "3", "--votes", "200", "--validation", "0", "--strides", "1", "--connect", endpoint,
               "--quiet", "--timings-file", str(timings)]  # fmt: skip
        laptop = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, preexec_fn=place)
        try:
            st = dm.loop.run(seconds)
            delivered = json.loads(watcher.stdout.readline())["rows_per_s"]
        finally:
            laptop.send_signal(signal.SIGINT)
            try:
                laptop.wait(timeout=10)
            except subprocess.TimeoutExpired:
                laptop.kill()
            if watcher.poll() is None:
                watcher.kill()
            watcher.wait()
            node.close()
    latency = json.loads(timings.read_text()) if timings.exists() else []
    return {"ticks": st.ticks, "misses": st.deadline_misses, "telemetry_per_s": delivered, "latency_s": latency}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo bench net", description=__doc__)
    ap.add_argument("--seconds", type=float, default=40.0)
    add_realtime_arguments(ap, "the daemon's process on CPU 0, the laptop's processes and the simulated motors on the others")
    ap.add_argument("--watch", default=None, help=argparse.SUPPRESS)  # child mode: the telemetry watcher
    ap.add_argument("--device-id", type=device_id, default="exo1", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.watch:
        watch(args.watch, args.device_id, args.seconds)
        return 0
    d = to_dict(load_exo_config())
    d["control"]["realtime_priority"] = args.rt_priority
    laptop_cpus = None  # with --cpu-split: the cores the laptop's processes (and the motors) get
    if args.cpu_split:
        laptop_cpus = other_cpus()
        d["control"]["cpu_affinity"] = [0]
        os.sched_setaffinity(0, {0})  # the daemon's process: its threads inherit this
    d["network"]["listen"] = [f"tcp/127.0.0.1:{free_port()}"]
    cfg = build(ExoConfig, d)
    print(f"daemon alone, real time, {args.seconds:g} s ...", file=sys.stderr, flush=True)
    a = alone(cfg, args.seconds, laptop_cpus)
    print(f"daemon + Zenoh + session + subscriber, {args.seconds:g} s ...", file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        b = with_session(cfg, args.seconds, Path(tmp), laptop_cpus)
    pa = 100 * a["misses"] / max(a["ticks"], 1)
    pb = 100 * b["misses"] / max(b["ticks"], 1)
    lat = np.array(b["latency_s"]) * 1e3
    print(f"\ndeadline misses at {cfg.control.rate_hz:g} Hz: daemon alone {a['misses']}/{a['ticks']} ({pa:.3f} %),"
          f" with Zenoh + session {b['misses']}/{b['ticks']} ({pb:.3f} %); ratio {pb / pa if pa else float('inf'):.2f}")  # fmt: skip
    print(f"telemetry samples delivered: {b['telemetry_per_s']:.0f} /s (one per {cfg.network.telemetry_every} ticks)")
    if len(lat):
        print(f"vote -> next trial applied on the daemon (Zenoh, loopback): median {np.median(lat):.1f} ms,"
              f" p95 {np.percentile(lat, 95):.1f} ms over {len(lat)} votes")  # fmt: skip
    else:
        print("no vote completed in the time given: raise --seconds")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

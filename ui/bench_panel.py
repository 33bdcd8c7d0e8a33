"""Panel benchmark: ``exo bench panel`` prints its figures.

One run, the daemon in real time at 1 kHz on the simulated exo with its Zenoh node:
``--seconds`` with no panel, then ``--seconds`` with the panel (in its own process, as on
the laptop) and two headless Chromium pages on it. Prints the panel's server CPU time
per update, the update rate each browser received, and the daemon's deadline misses
with the panel open vs closed (ratio). Here the panel and both browsers share the daemon's
machine (on the exo they run on the laptop). With ``--cpu-split`` (the default on a machine
of 2 or more cores) the control thread keeps CPU 0 to itself and the panel, the browsers
and the simulated motors run on the other cores, the nearest this machine comes to the
laptop being another computer; ``--no-cpu-split`` shares every core; ``--nice 10`` lowers
the panel's and the browsers' priority.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from daemon.assembly import build_daemon
from daemon.config_loader import build, to_dict
from daemon.network_node import DaemonNode
from daemon.settings import ExoConfig, load_exo_config, load_profile_table
from daemon.sim_walker import Treadmill

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage", "--enable-unsafe-swiftshader"]  # fmt: skip


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo bench panel", description=__doc__)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--nice", type=int, default=0, help="run the panel and the browsers at this niceness (they share our 2 cores)")
    ap.add_argument(
        "--cpu-split", action=argparse.BooleanOptionalAction, default=(os.cpu_count() or 1) >= 2, help="control thread alone on CPU 0"
    )
    ap.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority of the control thread (as on the SBC)")
    args = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    d = to_dict(load_exo_config())
    d["control"]["realtime_priority"] = args.rt_priority
    endpoint = f"tcp/127.0.0.1:{_port()}"
    d["network"]["listen"] = [endpoint]
    cfg = build(ExoConfig, d)
    port, oport = _port(), _port()
    with tempfile.TemporaryDirectory() as tmp, build_daemon(cfg, load_profile_table(), Treadmill(1.0), realtime=True) as dm:
        node = DaemonNode(cfg, dm.loop, dm.profile, Path(tmp) / "profiles.yaml").start()
        dm.loop.supervisor.request_assist()
        others = set(range(1, os.cpu_count() or 1))
        if args.cpu_split:
            motors_pid = getattr(dm.sim, "pid", None)
            if motors_pid is not None:
                os.sched_setaffinity(motors_pid, others)

        def run_loop() -> None:
            if args.cpu_split:
                os.sched_setaffinity(0, {0})  # this thread only
            dm.loop.run(2 * args.seconds + 10)

        loop_thread = threading.Thread(target=run_loop, daemon=True)
        loop_thread.start()
        print(f"daemon alone {args.seconds:g} s ...", file=sys.stderr, flush=True)
        time.sleep(1.0)
        m0, t0 = dm.loop.stats.deadline_misses, dm.loop.stats.ticks
        time.sleep(args.seconds)
        m1, t1 = dm.loop.stats.deadline_misses, dm.loop.stats.ticks
        stats_file = Path(tmp) / "panel.json"
        if args.cpu_split:  # this (main) thread starts the panel and the browsers: they inherit it
            os.sched_setaffinity(0, others)
        cmd = [sys.executable, "-m", "ui.cli", "--connect", endpoint, "--port", str(port), "--observer-port", str(oport),
               "--stats-file", str(stats_file)]  # fmt: skip
        nice = (lambda: os.nice(args.nice)) if args.nice else None
        panel = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, preexec_fn=nice)
        chromium = args.chromium
        if args.nice:  # the browsers too, through a wrapper
            wrapper = Path(tmp) / "chromium-nice"
            wrapper.write_text(f'#!/bin/sh\nexec nice -n {args.nice} {args.chromium} "$@"\n')
            wrapper.chmod(0o755)
            chromium = str(wrapper)
        frames = [0, 0]
        try:
            panel.stdout.readline()
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path=chromium, args=FLAGS)
                pages = []
                for i, p in enumerate((port, oport)):
                    page = browser.new_page()
                    page.on("websocket", lambda ws, i=i: ws.on("framereceived", lambda _f, i=i: frames.__setitem__(i, frames[i] + 1)))
                    page.goto(f"http://127.0.0.1:{p}")
                    pages.append(page)
                print(f"panel + two browsers {args.seconds:g} s ...", file=sys.stderr, flush=True)
                time.sleep(2.0)
                f0 = list(frames)
                m2, t2 = dm.loop.stats.deadline_misses, dm.loop.stats.ticks
                start = time.monotonic()
                while time.monotonic() - start < args.seconds:
                    pages[0].wait_for_timeout(200)  # keeps playwright's event loop delivering frame events
                m3, t3 = dm.loop.stats.deadline_misses, dm.loop.stats.ticks
                rates = [(frames[i] - f0[i]) / (time.monotonic() - start) for i in range(2)]
                browser.close()
        finally:
            panel.send_signal(signal.SIGTERM)
            panel.wait(timeout=10)
        dm.loop.request_stop()
        loop_thread.join(timeout=10)
        node.close()
        pstats = json.loads(stats_file.read_text()) if stats_file.exists() else {}
    closed = 100.0 * (m1 - m0) / max(t1 - t0, 1)
    opened = 100.0 * (m3 - m2) / max(t3 - t2, 1)
    arrangement = "control thread alone on CPU 0, the rest on the other cores" if args.cpu_split else "all on every core"
    print(f"\n{arrangement}; control thread SCHED_FIFO {args.rt_priority}" if args.rt_priority else f"\n{arrangement}")
    print(f"panel server CPU per update (both views): median {pstats.get('cpu_ms_median', float('nan')):.2f} ms;"
          f" updates pushed {pstats.get('updates', 0) / max(pstats.get('seconds', 1), 1e-9):.1f} /s")  # fmt: skip
    print(f"websocket messages received per second: browser 1 (panel) {rates[0]:.1f}, browser 2 (observer) {rates[1]:.1f}")
    print(f"daemon deadline misses at 1 kHz: panel closed {m1 - m0}/{t1 - t0} ({closed:.3f} %), open {m3 - m2}/{t3 - t2}"
          f" ({opened:.3f} %); ratio {opened / closed if closed else float('inf'):.2f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""A group walk through Zenoh routers: ``exo bench fleet`` prints its figures.

``--exos`` light publishers (one Zenoh client session each, all in one process: not daemons)
publish what an exo publishes (one payload per tick for all of them, stamped with its send
time), at the remote rate (the remote stream, 5 batches/s of 5 samples, and status 5/s) or
at full rate (30 batches/s of about 7 samples of every column, and status 5/s). They connect to one router; a
viewer (one client session subscribed to ``exo/*/remote/telemetry`` or ``exo/*/telemetry``
and ``exo/*/status``) connects to the same router, or, with ``--routers 2``, to a second
router joined to the first (a clinic's router and a server's).

Printed per configuration: the routers' CPU (% of one core, from /proc), delivery latency
p50/p99 (send to the viewer's callback, one machine, one clock) and the messages lost per exo.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from exo_bench.local import free_port, start_router
from exo_daemon.network.remote_stream import REMOTE_COLUMNS
from exo_protocol import wire
from exo_protocol.arguments import output_file
from exo_protocol.zenoh_session import close_session, open_zenoh

RATES = {"remote": (5.0, 5, REMOTE_COLUMNS), "full": (30.0, 7, wire.TELEMETRY_COLUMNS)}  # batches/s, rows, columns
STATUS_HZ = 5.0


def _cpu_s(pid: int) -> float:
    """s of CPU (user + system) process ``pid`` has used."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _batch(columns: list[str], rows: int, t0: float) -> list[list[float | None]]:
    """``rows`` plausible samples (a walking hip: angles, torques) from daemon time ``t0``."""
    out: list[list[float | None]] = []
    for i in range(rows):
        t = t0 + i * 0.005
        ph = (t % 1.1) / 1.1
        v = {"t": round(t, 3), "phase": round(100 * ph, 1), "speed": 1.02, "cycle_time": 1.1}
        vals = [v.get(c, round(0.3 * np.sin(2 * np.pi * (ph + 0.1 * j)), 3)) for j, c in enumerate(columns)]
        out.append([float(x) for x in vals])
    return out


class Publishers:
    """``n`` exos, one Zenoh client each, publishing on a thread at ``rate``."""

    def __init__(self, n: int, endpoint: str, rate: str) -> None:
        self.hz, self.rows, self.columns = RATES[rate]
        self.full = rate == "full"
        self.sessions = [open_zenoh("client", None, [endpoint], False, 3000) for _ in range(n)]
        self.pubs = []
        for i, z in enumerate(self.sessions):
            k = wire.keys(f"exo{i + 1:03d}")
            tel = z.declare_publisher(k.telemetry if self.full else k.remote_telemetry, congestion_control=zenoh.CongestionControl.DROP)
            st = z.declare_publisher(k.status, priority=zenoh.Priority.INTERACTIVE_HIGH, express=True)
            self.pubs.append((f"exo{i + 1:03d}", tel, st))
        self.sent: dict[str, int] = {d: 0 for d, _, _ in self.pubs}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        period = 1.0 / self.hz
        status_every = max(1, int(round(self.hz / STATUS_HZ)))
        n, due, t0 = 0, time.monotonic(), 0.0
        while not self._stop.is_set():
            rows = _batch(self.columns, self.rows, t0)
            t0 += period
            # One payload for every exo of the tick (stamped before the first put: a latency
            # measured from it includes the puts ahead of an exo's, never less than the truth).
            msg = wire.Telemetry(columns=list(self.columns), rows=rows, clock_t=float(n), clock_wall=time.time())
            payload = wire.encode(msg, validate=False)
            for dev, tel, st in self.pubs:
                tel.put(payload)
                self.sent[dev] += 1
                if n % status_every == 0:
                    s = wire.Status(dev, "assist", [], "table", None, "", n, 1.02, float(n), True, wearer="walker", cycle_time=1.1)
                    st.put(wire.encode(s))
            n += 1
            due += period
            self._stop.wait(max(0.0, due - time.monotonic()))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        for z in self.sessions:
            close_session(z, [])


class Viewer:
    """One client subscribed to every exo's telemetry (remote or full) and status."""

    def __init__(self, endpoint: str, full: bool) -> None:
        self.z = open_zenoh("client", None, [endpoint], False, 3000)
        self.lat: list[float] = []
        self.got: dict[str, int] = {}
        self.status = 0
        self.counting = False
        self.lock = threading.Lock()
        key = "exo/*/telemetry" if full else "exo/*/remote/telemetry"
        self.decl = [self.z.declare_subscriber(key, self._on_tel), self.z.declare_subscriber("exo/*/status", self._on_status)]

    def _on_tel(self, sample: zenoh.Sample) -> None:
        now = time.time()
        msg = wire.decode_as(sample.payload.to_bytes(), wire.Telemetry)
        dev = str(sample.key_expr).split("/")[1]
        with self.lock:
            if self.counting:
                self.got[dev] = self.got.get(dev, 0) + 1
                self.lat.append(now - (msg.clock_wall or now))

    def _on_status(self, sample: zenoh.Sample) -> None:
        with self.lock:
            if self.counting:
                self.status += 1

    def close(self) -> None:
        close_session(self.z, self.decl)


def run(exos: int, routers: int, rate: str, seconds: float) -> dict:
    a_port = free_port()
    procs = [start_router(f"tcp/127.0.0.1:{a_port}")]
    view_port = a_port
    pubs = viewer = None
    try:
        if routers == 2:
            view_port = free_port()
            procs.append(start_router(f"tcp/127.0.0.1:{view_port}", f"tcp/127.0.0.1:{a_port}"))
        pubs = Publishers(exos, f"tcp/127.0.0.1:{a_port}", rate)
        viewer = Viewer(f"tcp/127.0.0.1:{view_port}", rate == "full")
        time.sleep(1.0)  # routes declared
        pubs.start()
        time.sleep(1.0)
        cpu0 = [_cpu_s(p.pid) for p in procs]
        sent0 = dict(pubs.sent)
        with viewer.lock:
            viewer.counting = True
        t0 = time.monotonic()
        time.sleep(seconds)
        with viewer.lock:
            viewer.counting = False
            got, lat, status = dict(viewer.got), list(viewer.lat), viewer.status
        sent = {d: pubs.sent[d] - sent0[d] for d in sent0}
        wall = time.monotonic() - t0
        cpu = [100.0 * (_cpu_s(p.pid) - c) / wall for p, c in zip(procs, cpu0)]
    finally:
        for x in (pubs, viewer):
            if x is not None:
                x.close()
        for p in procs:
            p.terminate()
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
    # A message in flight at either edge of the window may count on one side only: +-1 per exo.
    lost = [max(0, sent[d] - got.get(d, 0) - 1) for d in sent]
    la = np.array(lat) if lat else np.array([np.nan])
    return {
        "exos": exos,
        "routers": routers,
        "rate": rate,
        "seconds": round(wall, 1),
        "router_cpu_pct": [round(c, 1) for c in cpu],
        "latency_p50_ms": round(1000 * float(np.nanpercentile(la, 50)), 1),
        "latency_p99_ms": round(1000 * float(np.nanpercentile(la, 99)), 1),
        "telemetry_per_s": round(sum(got.values()) / wall, 1),
        "status_per_s": round(status / wall, 1),
        "lost_per_exo_max": max(lost),
        "lost_total": sum(lost),
        "sent_total": sum(sent.values()),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo bench fleet", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--exos", type=int, default=20)
    ap.add_argument("--routers", default="1,2", help="1, 2 or both (1,2): the viewer on the exos' router or on a second joined to it")
    ap.add_argument("--rates", default="remote,full", help="remote, full or both")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--json", type=output_file, default=None)
    args = ap.parse_args(argv)
    # SIGTERM unwinds like Ctrl-C, so the routers and daemons this run started are stopped too
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    if not 1 <= args.exos <= 500:
        ap.error(f"--exos must be 1 to 500, got {args.exos}")
    routers = [r.strip() for r in args.routers.split(",") if r.strip()]
    rates = [r.strip() for r in args.rates.split(",") if r.strip()]
    if not routers or any(r not in ("1", "2") for r in routers):
        ap.error(f"--routers: give 1, 2 or 1,2; got {args.routers!r}")
    if not rates or any(r not in RATES for r in rates):
        ap.error(f"--rates: give remote, full or remote,full; got {args.rates!r}")
    if not 1.0 <= args.seconds <= 3600:
        ap.error(f"--seconds must be 1 to 3600, got {args.seconds}")
    out = []
    print(f"{args.exos} exos, {args.seconds:g} s each", flush=True)
    for rate in rates:
        for r in routers:
            res = run(args.exos, int(r), rate, args.seconds)
            out.append(res)
            cpu = " + ".join(f"{c:.0f} %" for c in res["router_cpu_pct"])
            print(
                f"{rate:>6} rate, {r} router{'s' if r == '2' else ' '}: router CPU {cpu}"
                f" · latency p50 {res['latency_p50_ms']:.1f} ms, p99 {res['latency_p99_ms']:.1f} ms"
                f" · {res['telemetry_per_s']:.0f} telemetry + {res['status_per_s']:.0f} status messages/s"
                f" · lost {res['lost_total']} of {res['sent_total']} (at most {res['lost_per_exo_max']} per exo)",
                flush=True,
            )
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

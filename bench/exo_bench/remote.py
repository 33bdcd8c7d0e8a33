"""Remote monitoring over a thin link: ``exo bench remote`` prints its figures.

The set-up, all on this machine: ``exo router`` stands for a server on the internet; the
simulated daemon (``exo daemon run``, a Zenoh client) reaches it through
:class:`exo_bench.link_emulator.LinkEmulator`, which shapes the exo's mobile link (round trip,
loss, uplink and downlink rates); a remote viewer (a Zenoh client of the router, on the
router's side of the link) subscribes to what a remote panel shows and sends e-stops.

For each link it prints: bytes per second the exo pushes into the link; e-stop -> reply time
and e-stop -> FAULT status at the viewer (the time a remote panel's banner needs before its
own refresh, at most 1/update_hz more); the age of telemetry samples at the viewer (p50/p99);
samples the daemon dropped. ``--outage S`` then cuts the link for S seconds: whether the exo
kept assisting (its strides went on), how soon the viewer noticed (the exo's liveliness token
gone), and how soon after the link's return status flowed again.

``--stream full`` has the viewer subscribe to the full-rate telemetry (what a local panel
shows), ``remote`` to the downsampled remote stream.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import zenoh

from exo_bench.link_emulator import Link, LinkEmulator
from exo_bench.local import EXO, free_port, start_router
from exo_protocol import wire
from exo_protocol.arguments import integer, number, output_file
from exo_protocol.zenoh_session import NoAnswer, ask, close_session, open_zenoh

DEVICE = "exo1"


def client_config(folder: Path, connect: str) -> Path:
    """A copy of the shipped exo config in ``folder`` with the exo a Zenoh client of ``connect``."""
    src = resources.files("exo_daemon") / "data" / "config"
    for name in ("exo.yaml", "profiles.yaml"):
        (folder / name).write_text((src / name).read_text())
    text = (folder / "exo.yaml").read_text()
    text, n = re.subn(r"(?m)^  mode: peer\b", "  mode: client", text)
    text, m = re.subn(r"(?m)^  listen: \[.*?\]", "  listen: []", text)
    text, k = re.subn(r"(?m)^  connect: \[.*?\]", f'  connect: ["{connect}"]', text)
    if (n, m, k) != (1, 1, 1):
        raise RuntimeError("the shipped exo.yaml's network section is not as this benchmark expects")
    (folder / "exo.yaml").write_text(text)
    return folder


@dataclass
class Viewer:
    """A remote viewer's Zenoh client of the router: what it heard, and when (time.time(), s)."""

    endpoint: str
    stream: str
    status: list[tuple[float, wire.Status]] = field(default_factory=list)
    ages: list[float] = field(default_factory=list)
    samples: int = 0
    alive: list[tuple[float, bool]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.z = open_zenoh("client", None, [self.endpoint], False, 3000)
        k = wire.keys(DEVICE)
        key = k.telemetry if self.stream == "full" else k.remote_telemetry
        self._decl = [
            self.z.declare_subscriber(k.status, self._on_status),
            self.z.declare_subscriber(key, self._on_telemetry),
            self.z.liveliness().declare_subscriber(k.alive, self._on_alive, history=True),
        ]
        self.lock = threading.Lock()

    def _on_status(self, sample: zenoh.Sample) -> None:
        now = time.time()
        try:
            msg = wire.decode_as(sample.payload.to_bytes(), wire.Status)
        except wire.ProtocolError:
            return
        with self.lock:
            self.status.append((now, msg))

    def _on_telemetry(self, sample: zenoh.Sample) -> None:
        now = time.time()
        try:
            msg = wire.decode_as(sample.payload.to_bytes(), wire.Telemetry)
        except wire.ProtocolError:
            return
        if msg.clock_t is None or msg.clock_wall is None or not msg.rows:
            return
        t = msg.columns.index("t")
        with self.lock:
            self.samples += len(msg.rows)
            # a sample's wall time: the batch's wall clock less how long before the batch it was taken
            self.ages.extend(now - (msg.clock_wall - (msg.clock_t - float(r[t] or 0.0))) for r in msg.rows)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.alive.append((time.time(), sample.kind == zenoh.SampleKind.PUT))

    def latest(self) -> tuple[float, wire.Status] | None:
        with self.lock:
            return self.status[-1] if self.status else None

    def wait_status(self, cond, since: float, timeout: float) -> float | None:
        """time.time() of the first status after ``since`` for which ``cond`` holds, or None."""
        end = time.time() + timeout
        while time.time() < end:
            with self.lock:
                hit = next((at for at, s in self.status if at >= since and cond(s)), None)
            if hit is not None:
                return hit
            time.sleep(0.005)
        return None

    def ask(self, key: str, msg: wire.Message, timeout: float) -> wire.Message:
        return wire.decode(ask(self.z, key, wire.encode(msg), timeout))

    def close(self) -> None:
        close_session(self.z, self._decl)


@dataclass
class RemoteResult:
    link: str
    up_Bps: float
    down_Bps: float
    estop_reply_s: list[float]
    estop_banner_s: list[float]
    age_p50_s: float | None
    age_p99_s: float | None
    samples_per_s: float
    outage: dict | None = None

    def line(self) -> str:
        def ms(xs: list[float]) -> str:
            return "no reply" if not xs else f"{1000 * float(np.median(xs)):.0f}/{1000 * max(xs):.0f} ms"

        age = "-" if self.age_p50_s is None else f"{1000 * self.age_p50_s:.0f}/{1000 * (self.age_p99_s or 0):.0f} ms"
        return (
            f"{self.link:<34} {self.up_Bps / 1024:6.1f} KiB/s up {self.down_Bps / 1024:5.1f} down · e-stop reply {ms(self.estop_reply_s)}"
            f" · FAULT at viewer {ms(self.estop_banner_s)} (median/max) · telemetry age p50/p99 {age} · {self.samples_per_s:.0f} samples/s"
        )


def _stop(p: subprocess.Popen | None) -> None:
    if p is not None and p.poll() is None:
        p.terminate()
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()


def run_link(
    name: str, link: Link, seconds: float, estops: int, stream: str, outage_s: float = 0.0, router_restart: bool = False
) -> RemoteResult:
    """One link: router, emulator, daemon (client through it), viewer; the figures."""
    rport = free_port()
    router: subprocess.Popen | None = None
    tmp = Path(tempfile.mkdtemp(prefix="exo-remote-"))
    daemon = None
    viewer = None
    try:
        router = start_router(f"tcp/127.0.0.1:{rport}")
        with LinkEmulator(link, ("127.0.0.1", rport)) as em:
            cfg = client_config(tmp, f"tcp/127.0.0.1:{em.port}")
            env = os.environ | {"EXO_CONFIG_DIR": str(cfg), "PYTHONUNBUFFERED": "1"}
            daemon = subprocess.Popen(
                [*EXO, "daemon", "run", "--config", str(cfg)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
            )
            viewer = Viewer(f"tcp/127.0.0.1:{rport}", stream)
            k = wire.keys(DEVICE)
            if viewer.wait_status(lambda s: True, 0.0, 60.0) is None:
                daemon.terminate()
                out = daemon.communicate(timeout=20)[0] if daemon.stdout else ""
                raise RuntimeError(f"no status from the daemon through the link within 60 s; it said:\n{out[-2000:]}")
            viewer.ask(k.state, wire.StateRequest(op="assist"), 30.0)
            viewer.wait_status(lambda s: s.state == "assist", 0.0, 30.0)
            # measure
            up0, down0, t0 = em.bytes_up, em.bytes_down, time.time()
            with viewer.lock:
                viewer.ages.clear()
                viewer.samples = 0
            time.sleep(seconds)
            up_Bps, down_Bps = (em.bytes_up - up0) / (time.time() - t0), (em.bytes_down - down0) / (time.time() - t0)
            with viewer.lock:
                ages = list(viewer.ages)
                rate = viewer.samples / (time.time() - t0)
            replies, banners = [], []
            for _ in range(estops):
                sent = time.time()
                try:
                    viewer.ask(k.estop, wire.EStop(reason="bench", source="remote viewer"), 10.0)
                    replies.append(time.time() - sent)
                except NoAnswer:
                    pass
                seen = viewer.wait_status(lambda s: s.state == "fault", sent, 10.0)
                if seen is not None:
                    banners.append(seen - sent)
                if not _back_to_assist(viewer, k, 30.0):
                    last = viewer.latest()
                    stuck = f"the exo did not assist again within 30 s of an e-stop: faults {last[1].faults if last else '?'}"
                    print(f"  {name}: {stuck}; no more e-stops on this link", flush=True)
                    break
            outage = _outage(em, viewer, outage_s) if outage_s > 0 else None
            if router_restart:
                restarted = time.time()
                _stop(router)
                router = start_router(f"tcp/127.0.0.1:{rport}")
                back = viewer.wait_status(lambda s: True, time.time(), 60.0)
                outage = (outage or {}) | {"router_restart_status_again_s": None if back is None else back - restarted}
        ages_a = np.array(ages) if ages else None
        return RemoteResult(
            name, up_Bps, down_Bps, replies, banners,
            None if ages_a is None else float(np.percentile(ages_a, 50)),
            None if ages_a is None else float(np.percentile(ages_a, 99)),
            rate, outage,
        )  # fmt: skip
    finally:
        if viewer is not None:
            viewer.close()
        for p in (daemon, router):
            _stop(p)
        shutil.rmtree(tmp, ignore_errors=True)


def _back_to_assist(viewer: Viewer, k: wire.KeyExprs, timeout: float) -> bool:
    """Reset and assist until a status says ``assist`` (a reset is refused while another fault's
    condition holds); False if it never did within ``timeout`` s."""
    end = time.time() + timeout
    while time.time() < end:
        try:
            reset = viewer.ask(k.state, wire.StateRequest(op="reset"), 10.0)
            on = viewer.ask(k.state, wire.StateRequest(op="assist"), 10.0)
        except (NoAnswer, wire.ProtocolError):
            continue
        asked = time.time()
        if getattr(reset, "ok", False) and getattr(on, "ok", False) and viewer.wait_status(lambda s: s.state == "assist", asked, 5.0):
            return True
        time.sleep(0.5)
    return False


def _outage(em: LinkEmulator, viewer: Viewer, outage_s: float) -> dict:
    """Cut the link for ``outage_s`` s: did the exo assist on, when did the viewer notice, when did it recover."""
    before = viewer.latest()
    cut_at = time.time()
    em.cut()
    time.sleep(outage_s)
    with viewer.lock:
        gone = next((at for at, up in viewer.alive if at >= cut_at and not up), None)
        last_status = max((at for at, _ in viewer.status if at <= cut_at + outage_s), default=None)
    back_at = time.time()
    em.restore()
    first = viewer.wait_status(lambda s: True, back_at + 1e-3, 30.0)
    after = viewer.latest()
    strides_on = None
    if before is not None and after is not None:
        strides_on = after[1].strides - before[1].strides
    return {
        "outage_s": outage_s,
        "viewer_saw_offline_after_s": None if gone is None else gone - cut_at,
        "last_status_before_cut_s": None if last_status is None else last_status - cut_at,
        "status_again_after_s": None if first is None else first - back_at,
        "state_before": None if before is None else before[1].state,
        "state_after": None if after is None else after[1].state,
        "faults_after": [] if after is None else after[1].faults,
        "strides_during": strides_on,
    }


# Named links: round trip, uplink (the exo's, bit/s), loss-equivalent; downlinks 4x the uplink.
LINKS = {
    "lan": Link.symmetric_rtt(0.002, None, None),
    "20ms-1M": Link.symmetric_rtt(0.020, 1e6, 4e6),
    "20ms-1M-2%": Link.symmetric_rtt(0.020, 1e6, 4e6, loss=0.02),
    "150ms-1M": Link.symmetric_rtt(0.150, 1e6, 4e6),
    "150ms-256k": Link.symmetric_rtt(0.150, 256e3, 1e6),
    "150ms-256k-2%": Link.symmetric_rtt(0.150, 256e3, 1e6, loss=0.02),
    "300ms-1M-5%": Link.symmetric_rtt(0.300, 1e6, 4e6, loss=0.05, jitter_s=0.02),
    "300ms-256k-5%": Link.symmetric_rtt(0.300, 256e3, 1e6, loss=0.05, jitter_s=0.02),
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo bench remote", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    links_help = f"comma-separated, of: {', '.join(LINKS)}".replace("%", "%%")  # argparse formats help with %
    ap.add_argument("--links", default="150ms-256k", help=links_help)
    ap.add_argument("--seconds", type=number(gt=0, le=3600), default=10.0, help="s of steady streaming measured per link")
    ap.add_argument("--estops", type=integer(ge=0, le=1000), default=3, help="e-stops sent by the viewer per link")
    ap.add_argument("--stream", choices=("full", "remote"), default="remote")
    ap.add_argument("--outage", type=number(ge=0, le=3600), default=0.0, help="s of link outage after the measurements (0: none)")
    ap.add_argument("--router-restart", action="store_true", help="then restart the router: how soon status flows again")
    ap.add_argument("--json", type=output_file, default=None)
    args = ap.parse_args(argv)
    # SIGTERM unwinds like Ctrl-C, so the routers and daemons this run started are stopped too
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    names = [n.strip() for n in args.links.split(",") if n.strip()]
    bad = [n for n in names if n not in LINKS]
    if bad:
        ap.error(f"--links: unknown link {bad[0]!r}: choose from {', '.join(LINKS)}")
    results = []
    print(f"stream: {args.stream}; {args.seconds:g} s per link, {args.estops} e-stops", flush=True)
    for n in names:
        r = run_link(n, LINKS[n], args.seconds, args.estops, args.stream, args.outage, args.router_restart)
        print(r.line(), flush=True)
        if r.outage:
            print("  outage:", json.dumps({k: (round(v, 2) if isinstance(v, float) else v) for k, v in r.outage.items()}), flush=True)
        results.append(r.__dict__)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

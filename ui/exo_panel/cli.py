"""``exo panel``: the web panel (experimenter port and a read-only observer port)."""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from pathlib import Path

from exo_panel.panel import Panel, PortBusy
from exo_panel.settings import PanelSettings
from exo_panel.stream import STREAMS
from exo_protocol.arguments import device_id, output_file, port, port_or_off
from exo_protocol.zenoh_session import ZenohUnavailable


def refresh_option_error(update_hz: float | None, scene_hz: float | None, plot_points: int) -> str | None:
    """What is wrong with ``--update-hz``, ``--scene-hz`` (None: not given) and ``--plot-points``, or None."""
    for flag, hz in (("--update-hz", update_hz), ("--scene-hz", scene_hz)):
        if hz is not None and not (math.isfinite(hz) and hz > 0):
            return f"{flag} must be a finite number > 0, got {hz}"
    if plot_points < 2:
        return f"--plot-points must be >= 2, got {plot_points}"
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo panel", description=__doc__)
    ap.add_argument("--device-id", type=device_id, default="exo1")
    ap.add_argument("--connect", action="append", default=None, help="daemon or router endpoint (default tcp/127.0.0.1:7447)")
    ap.add_argument("--host", default="127.0.0.1", help="address the web servers bind (0.0.0.0 to serve other machines)")
    ap.add_argument("--port", type=port, default=8080, help="experimenter / wearer panel (votes, e-stop)")
    ap.add_argument("--observer-port", type=port_or_off, default=8081, help="read-only observer view; -1 for none")
    ap.add_argument("--update-hz", type=float, default=25.0)
    ap.add_argument("--scene-hz", type=float, default=None, help="updates per second of the 3D pose (default: at every update)")
    ap.add_argument("--plot-points", type=int, default=400, help="at most this many samples per live-plot series (>= 2)")
    ap.add_argument("--panel-width", type=int, default=PanelSettings.panel_width_px, help="px of the main (right) panel: state and actions")
    ap.add_argument(
        "--plots-width", type=int, default=PanelSettings.plots_width_px, help="px of the live plots (left); the 3D scene takes the rest"
    )
    ap.add_argument("--zenoh-config", default=None)
    ap.add_argument(
        "--stream",
        choices=STREAMS,
        default="auto",
        help="telemetry: full (the exo's own network), remote (25 samples/s, about 2 KiB/s, for the internet) or auto: "
        "full when every --connect endpoint is on this machine or a private network",
    )
    ap.add_argument("--stats-file", type=output_file, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    why = refresh_option_error(args.update_hz, args.scene_hz, args.plot_points)
    if why:
        ap.error(why)
    for name in ("panel_width", "plots_width"):
        if not 200 <= getattr(args, name) <= 4000:
            ap.error(f"--{name.replace('_', '-')} must be 200 to 4000 px, got {getattr(args, name)}")
    settings = PanelSettings(
        device_id=args.device_id,
        connect=tuple(args.connect or ["tcp/127.0.0.1:7447"]),
        host=args.host,
        port=args.port,
        observer_port=None if args.observer_port < 0 else args.observer_port,
        update_hz=args.update_hz,
        scene_hz=args.scene_hz,
        plot_points=args.plot_points,
        zenoh_config=args.zenoh_config,
        stream=args.stream,
        panel_width_px=args.panel_width,
        plots_width_px=args.plots_width,
    )
    try:
        panel = Panel(settings).start()
    except PortBusy as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except ZenohUnavailable as err:
        print(f"error: {err}", file=sys.stderr)
        return 3
    signal.signal(signal.SIGTERM, lambda *_: panel.stop())
    signal.signal(signal.SIGINT, lambda *_: panel.stop())
    try:
        observer = f"  observer (read-only): {panel.urls[1]}" if len(panel.urls) > 1 else ""
        print(f"panel: {panel.urls[0]}{observer}  telemetry: the {panel.stream} stream", flush=True)
        t0 = time.monotonic()
        panel.serve_forever()
    finally:
        if args.stats_file:
            cpu = sorted(panel.refresh_s)
            since = panel.first_update_at or t0  # pushes per second of pushing, not of starting up
            med = 1e3 * cpu[len(cpu) // 2] if cpu else None
            stats = {"updates": panel.updates, "seconds": time.monotonic() - since, "cpu_ms_median": med}
            Path(args.stats_file).write_text(json.dumps(stats))
        panel.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

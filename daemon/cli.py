"""``exo daemon``: run the exo daemon (simulated exo by default), calibrate the speed model."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import time
from pathlib import Path

from daemon.assembly import build_daemon
from daemon.control.observers import StopAfterDistance
from daemon.control.run_summary import RunSummary
from daemon.gait.cycle_detector import fit_speed_model
from daemon.network.node import DaemonNode
from daemon.settings import ExoConfig, load_exo_config, load_profile_table
from daemon.simulation.walker import OutdoorRoute, Treadmill
from daemon.systemd_notify import HealthWatchdog, sd_notify
from shared.config_loader import DEFAULT_CONFIG_DIR, ConfigError, build, to_dict


def _install_signal_handlers(loop) -> None:
    def stop(signum, _frame):
        logging.getLogger("exo").info("signal %s: stopping", signal.Signals(signum).name)
        loop.request_stop()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)


def _with_overrides(cfg, args: argparse.Namespace):
    """Command-line overrides of the network endpoints and device id (validated like YAML)."""
    if not (args.listen or args.connect or args.device_id):
        return cfg
    d = to_dict(cfg)
    if args.listen:
        d["network"]["listen"] = args.listen
    if args.connect:
        d["network"]["connect"] = args.connect
    if args.device_id:
        d["device_id"] = args.device_id
    return build(ExoConfig, d)


def cmd_sim(args: argparse.Namespace) -> int:
    cfg = _with_overrides(load_exo_config(args.config), args)
    table_path = args.profiles or DEFAULT_CONFIG_DIR / "profiles.yaml"
    table = load_profile_table(table_path, cfg.safe_bounds)
    if cfg.can.interface != "virtual" and args.cmd == "sim":
        raise ValueError("`exo daemon sim` needs can.interface: virtual; use `exo daemon run` on hardware")
    schedule = None
    if cfg.can.interface == "virtual":
        schedule = OutdoorRoute(cfg.simulation.route_m) if args.route else Treadmill(args.speed)
    summary = RunSummary()
    duration = None if args.duration <= 0 else args.duration
    with build_daemon(cfg, table, schedule, realtime=args.realtime, observers=[summary], mode=args.mode, pace=args.pace) as dm:
        if args.trial:
            dm.profile.set_trial([float(v) for v in args.trial.split(",")])
        _install_signal_handlers(dm.loop)
        if args.until_m is not None and dm.sim is not None:
            dm.loop.observers.append(StopAfterDistance(dm, args.until_m))
        node = DaemonNode(cfg, dm.loop, dm.profile, table_path).start() if args.network else None
        watchdog = HealthWatchdog(lambda: dm.loop.health_tick).start()
        try:
            dm.loop.supervisor.request_assist()
            if schedule is None:
                where = f"{cfg.can.interface} {cfg.can.channel}"
            else:
                walk = f"outdoor route ({cfg.simulation.route_m:g} m)" if args.route else f"treadmill at {args.speed} m/s"
                where = "simulated exo, " + walk
            clock = "real time" if args.realtime or schedule is None else "simulated time" + (f" x{args.pace:g}" if args.pace else "")
            net = f", Zenoh device '{cfg.device_id}' on {', '.join(cfg.network.listen + cfg.network.connect)}" if node else ""
            span = "until stopped" if duration is None else f"{duration:g} s"
            print(f"exo daemon: {where}, {span} {clock}{net}", flush=True)
            sd_notify("READY=1")
            t0 = time.perf_counter()
            stats = dm.loop.run(duration)
            wall = time.perf_counter() - t0
        finally:
            sd_notify("STOPPING=1")
            watchdog.stop()
            if node is not None:
                node.close()
        walked = dm.sim.distance if dm.sim is not None else float("nan")
        fig = summary.figures() | {"deadline_misses": stats.deadline_misses, "wall_s": wall, "walked_m": walked}
    if args.summary_file:
        Path(args.summary_file).write_text(json.dumps(fig, indent=1))
    if args.json:
        print(json.dumps(fig, indent=1))
    else:
        print(
            f"ticks {fig['ticks']}  deadline misses {fig['deadline_misses']}  wall {wall:.1f} s"
            f"  walked {fig['walked_m']:.0f} m\n"
            f"tracking RMSE: estimate vs desired {fig['rmse_estimate_vs_desired_nm']:.3f} Nm,"
            f" true vs desired {fig['rmse_true_vs_desired_nm']:.3f} Nm; speed RMSE {fig['rmse_speed_mps']:.4f} m/s\n"
            f"tick compute median {fig['tick_compute_us_median']:.0f} us, p99 {fig['tick_compute_us_p99']:.0f} us;"
            f" peak command {fig['peak_command_nm']:.2f} Nm; faults: {fig['faults'] or 'none'}"
        )
    print("shutdown complete: torque ramped to zero, zero sent, motors out of motor mode", flush=True)
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Fit A, B, K of ``v = A exp(K T) + B`` from a CSV of ``cycle_time_s,speed_mps`` rows."""
    rows = []
    for i, line in enumerate(Path(args.pairs).read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#") or line[0].isalpha():
            continue
        try:
            t, v = (float(x) for x in line.split(",")[:2])
        except ValueError:
            print(f"{args.pairs}:{i}: expected 'cycle_time_s,speed_mps', got {line!r}", file=sys.stderr)
            return 2
        rows.append((t, v))
    try:
        a, b, k = fit_speed_model([r[0] for r in rows], [r[1] for r in rows])
    except (ValueError, RuntimeError) as err:
        print(f"cannot fit the speed model: {err}", file=sys.stderr)
        return 2
    print(f"# fitted from {len(rows)} pairs; paste under 'gait:' in config/exo.yaml")
    print(f"speed_a: {a:.4f}\nspeed_b: {b:.4f}\nspeed_k: {k:.4f}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo daemon", description=__doc__)
    ap.add_argument("--config", type=Path, default=None, help="exo.yaml (default: config/exo.yaml)")
    ap.add_argument("--profiles", type=Path, default=None, help="profiles.yaml (default: config/profiles.yaml)")
    ap.add_argument("-v", "--verbose", action="store_true")
    ap.add_argument("--listen", action="append", default=None, help="Zenoh endpoint to listen on (repeatable; overrides exo.yaml)")
    ap.add_argument("--connect", action="append", default=None, help="Zenoh endpoint to connect to (repeatable)")
    ap.add_argument("--device-id", default=None, help="overrides device_id")
    sub = ap.add_subparsers(dest="cmd", required=True)
    sim = sub.add_parser("sim", help="run the daemon on the simulated exo and print a summary")
    where = sim.add_mutually_exclusive_group()
    where.add_argument("--speed", type=float, default=1.0, help="treadmill speed, m/s")
    where.add_argument("--route", action="store_true", help="the outdoor route (slow / normal / fast)")
    sim.add_argument("--duration", type=float, default=30.0, help="seconds (simulated or real); 0 = until stopped")
    sim.add_argument("--realtime", action="store_true", help="run on the wall clock instead of simulated time")
    sim.add_argument("--pace", type=float, default=None, help="simulated seconds per wall second (default: as fast as possible)")
    sim.add_argument("--network", action="store_true", help="serve Zenoh (telemetry, commands) as on the exo")
    sim.add_argument("--mode", choices=["table", "off"], default="table", help="speed-adaptive table or no assistance")
    sim.add_argument("--trial", default=None, help="fixed parameters a1,b1,a2,b2,a3,b3 instead of the table")
    sim.add_argument("--until-m", type=float, default=None, help="stop once the simulated wearer has walked this far (m)")
    sim.add_argument("--json", action="store_true")
    sim.add_argument("--summary-file", default=None, help="also write the figures as JSON to this file")
    run = sub.add_parser("run", help="run the daemon as configured (socketcan on the SBC), with Zenoh; until stopped")
    run.set_defaults(
        speed=1.0,
        route=False,
        duration=0.0,
        realtime=True,
        pace=None,
        network=True,
        mode="table",
        trial=None,
        json=False,
        summary_file=None,
    )
    cal = sub.add_parser("calibrate", help="fit the speed model from (cycle time, speed) pairs")
    cal.add_argument("pairs", type=Path, help="CSV: cycle_time_s,speed_mps")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(asctime)s %(name)s %(message)s")
    try:
        if args.cmd in ("sim", "run"):
            return cmd_sim(args)
        return cmd_calibrate(args)
    except ConfigError as err:
        print(f"config error: {err}", file=sys.stderr)
        return 2
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())

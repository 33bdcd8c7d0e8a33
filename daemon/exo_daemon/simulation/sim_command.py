"""``exo daemon sim``: the daemon on the simulated exo for a while, then a summary.

The wearer walks a treadmill (``--speed``), the paper's 800 m slow / normal / fast route
(bare ``--route``) or a named route (``--route park``, :mod:`exo_daemon.simulation.outdoor_walk`);
the motors are :class:`exo_daemon.simulation.backend.SimulatedMotors` whatever
``motors.backend`` says, in simulated time unless ``--realtime``. The start-up, the Zenoh node
and the shutdown are ``exo daemon run``'s own (:func:`exo_daemon.cli.serve`).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from pathlib import Path

from exo_daemon.cli import RunPlan, config_paths, positive_finite, serve, with_overrides
from exo_daemon.control.run_summary import RunFigures, RunSummary
from exo_daemon.control.table_file import read_tables
from exo_daemon.settings import ExoConfig, load_exo_config
from exo_daemon.simulation.backend import SimulatedMotors
from exo_daemon.simulation.outdoor_walk import ROUTES, Route, named_route
from exo_daemon.simulation.simulated_exo import SimulatedExo
from exo_daemon.simulation.walk_record import WALK_FILE_MAX_ROWS, WalkRecorder, walk_view
from exo_daemon.simulation.walker import OutdoorRoute, SpeedSchedule, Treadmill
from exo_daemon.stop_signals import StopSignals
from exo_protocol import wire
from exo_protocol.arguments import output_file
from exo_protocol.config_loader import build, config_file, to_dict
from exo_protocol.profile import Profile
from exo_protocol.seeds import seed_arg


def add_arguments(sim: argparse.ArgumentParser) -> None:
    """The arguments of ``exo daemon sim`` (beside the config and network ones all subcommands share)."""
    sim.add_argument("--profiles", type=Path, default=None, help="profiles.yaml (default: beside exo.yaml)")
    where = sim.add_mutually_exclusive_group()
    where.add_argument("--speed", type=float, default=1.0, help="treadmill speed, m/s")
    where.add_argument(
        "--route",
        nargs="?",
        const="800m",
        default=None,
        choices=["800m", *ROUTES],
        metavar="NAME",
        help=f"walk a route: {', '.join(ROUTES)} (exo_daemon.simulation.outdoor_walk), or bare: the 800 m slow / normal / fast route",
    )
    sim.add_argument("--seed", type=seed_arg, default=None, help="simulation.seed: the route's layout and the wearer's variability")
    sim.add_argument("--duration", type=float, default=30.0, help="seconds (simulated or real); 0 = until stopped")
    sim.add_argument("--realtime", action="store_true", help="run on the wall clock instead of simulated time")
    sim.add_argument("--pace", type=float, default=None, help="simulated seconds per wall second (default: as fast as possible)")
    sim.add_argument("--network", action="store_true", help="serve Zenoh (telemetry, commands) as on the exo")
    sim.add_argument("--mode", choices=["table", "off"], default="table", help="speed-adaptive table or no assistance")
    sim.add_argument("--trial", default=None, help="fixed parameters a1,b1,a2,b2,a3,b3 instead of the table")
    sim.add_argument("--until-m", type=float, default=None, help="stop once the simulated wearer has walked this far (m)")
    sim.add_argument("--record", type=Path, default=None, help="record every stream to this MCAP file (needs --network)")
    sim.add_argument("--json", action="store_true")
    sim.add_argument("--summary-file", type=output_file, default=None, help="also write the figures as JSON to this file")
    sim.add_argument("--progress-file", type=output_file, default=None, help="write the metres walked to this file once a second")
    sim.add_argument(
        "--walk-file", type=output_file, default=None,
        help="save the walk at about 100 samples/s beside the wearer's truth to this .npz (exo demo draws it);"
             " past an hour it is thinned to keep its memory bounded",
    )  # fmt: skip
    sim.set_defaults(func=cmd_sim)


def cmd_sim(args: argparse.Namespace, stop: StopSignals) -> int:
    """The daemon on the simulated exo for ``--duration`` seconds, then a summary."""
    positive_finite("--duration", args.duration, allow_zero=True)
    positive_finite("--pace", args.pace)
    positive_finite("--speed", args.speed)
    positive_finite("--until-m", args.until_m)
    exo_yaml, profiles = config_paths(args.config)
    cfg = with_overrides(load_exo_config(exo_yaml), args)
    if args.profiles is None and not profiles.exists():  # an exo.yaml of its own: the config folder's table
        profiles = config_file("profiles.yaml")
    table_path = args.profiles or profiles
    tables = read_tables(table_path, cfg.safe_bounds, cfg.actuator.peak_torque)
    table = tables.active()
    if args.seed is not None:
        cfg = build(ExoConfig, to_dict(cfg) | {"simulation": to_dict(cfg.simulation) | {"seed": args.seed}})
    schedule: SpeedSchedule = Treadmill(args.speed)
    if args.route == "800m":
        schedule = OutdoorRoute(cfg.simulation.route_m)
    elif args.route is not None:
        schedule = named_route(args.route, cfg.simulation.seed)
    trial = table.limits.admit(Profile.of([float(v) for v in args.trial.split(",")]), "--trial") if args.trial else None
    until_m = args.until_m
    if isinstance(schedule, Route) and until_m is None:
        until_m = schedule.length_m  # a named route ends at its end (or at --duration)
    summary = RunSummary()
    plan = RunPlan(
        cfg,
        table,
        table_path,
        mode=args.mode,
        assist=True,
        network=args.network,
        duration_s=None if args.duration == 0 else args.duration,
        trial=trial,
        until_m=until_m,
        observers=[summary],
        record=args.record,
        tables=tables,
    )
    if args.record is not None and not args.network:
        raise ValueError("--record records what the Zenoh node publishes: add --network")
    if stop.requested:
        return 0
    motors = SimulatedMotors(cfg, schedule, realtime=args.realtime, pace=args.pace)
    plan.walked = lambda: motors.distance
    walk = None
    if args.walk_file is not None:
        if not isinstance(motors.sim, SimulatedExo):
            motors.close()
            raise ValueError("--walk-file needs the simulated exo in this process (not --realtime, simulation.realtime_motors: process)")
        view = walk_view(motors.sim.walker, cfg.simulation.route_m, cfg.simulation.seed)
        walk = WalkRecorder(view, every=max(1, round(cfg.control.rate_hz / 100)), max_rows=WALK_FILE_MAX_ROWS)
        plan.observers.append(walk)
    if args.progress_file is not None:
        plan.observers.append(WalkedFile(args.progress_file, lambda: motors.distance))
    if isinstance(schedule, Treadmill) and not (args.realtime and cfg.simulation.realtime_motors == "process"):
        plan.queryables["sim/treadmill"] = treadmill_handler(schedule)
    res = serve(plan, stop, motors)
    fig = SimFigures(**summary.figures(), deadline_misses=res.stats.deadline_misses, wall_s=res.wall_s, walked_m=res.walked_m)
    if args.summary_file:
        try:
            args.summary_file.write_text(json.dumps(fig, indent=1))
        except OSError as err:  # checked writable at the start: the disk, or the folder gone since
            raise ValueError(f"--summary-file {args.summary_file}: {err.strerror or err}") from None
    if walk is not None and args.walk_file is not None:
        try:
            walk.save(args.walk_file)
        except OSError as err:
            raise ValueError(f"--walk-file {args.walk_file}: {err.strerror or err}") from None
    print(json.dumps(fig, indent=1) if args.json else summary_text(fig))
    print("shutdown complete: torque ramped to zero, zero sent, motors out of motor mode", flush=True)
    return 0


class WalkedFile:
    """An observer that writes the metres walked to ``path`` once a second (wall clock), for
    a caller that shows the walk's progress (``exo demo``)."""

    def __init__(self, path: Path, distance: Callable[[], float]) -> None:
        self.path, self.distance = path, distance
        self._next = 0.0

    def offer(self, _sample: object) -> None:
        now = time.monotonic()
        if now >= self._next:
            self._next = now + 1.0
            try:
                self.path.write_text(f"{self.distance():.1f}\n")
            except OSError:  # a progress figure is not worth stopping the walk for
                self._next = math.inf


def treadmill_handler(treadmill: Treadmill) -> Callable[[bytes | None], bytes]:
    """The ``sim/treadmill`` command: a :class:`exo_protocol.wire.TreadmillSet` changes the
    simulated treadmill's speed (the wearer walks it from the next step on)."""

    def handle(payload: bytes | None) -> bytes:
        msg = wire.decode_as(payload, wire.TreadmillSet)
        before, treadmill.speed_mps = treadmill.speed_mps, msg.speed_mps
        print(f"treadmill: {before:g} -> {msg.speed_mps:g} m/s", flush=True)
        return wire.ok_reply(speed_mps=msg.speed_mps, before_mps=before)

    return handle


class SimFigures(RunFigures):
    """A simulated run's figures: the loop's, and the run's own."""

    deadline_misses: int  # ticks that missed their deadline (late starts included)
    wall_s: float  # s, the loop's wall time
    walked_m: float  # m the simulated wearer walked


def summary_text(fig: SimFigures) -> str:
    """The figures of a simulated run, in words."""
    return (
        f"ticks {fig['ticks']}  deadline misses {fig['deadline_misses']}  wall {fig['wall_s']:.1f} s"
        f"  walked {fig['walked_m']:.0f} m\n"
        f"tracking RMSE: estimate vs desired {fig['rmse_estimate_vs_desired_nm']:.3f} Nm,"
        f" true vs desired {fig['rmse_true_vs_desired_nm']:.3f} Nm; speed RMSE {fig['rmse_speed_mps']:.4f} m/s\n"
        f"tick compute median {fig['tick_compute_us_median']:.0f} us, p99 {fig['tick_compute_us_p99']:.0f} us;"
        f" peak command {fig['peak_command_nm']:.2f} Nm; faults: {fig['faults'] or 'none'}"
    )

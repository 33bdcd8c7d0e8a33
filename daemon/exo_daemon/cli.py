"""``exo daemon``: the exo daemon as deployed (``run``), on the simulated exo (``sim``), the
speed model's calibration (``calibrate``), and the simulated treadmill belt's speed (``treadmill``).

``run`` is what systemd starts: it takes its whole behaviour from the config folder
(``$EXO_CONFIG_DIR`` or ``--config``: ``exo.yaml`` and ``profiles.yaml``), drives the motors
``motors.backend`` names (:mod:`exo_daemon.motors.backend`) and starts in ``--mode off`` (no
torque until assistance is asked for over Zenoh) unless told ``--mode table``. ``sim``
(:mod:`exo_daemon.simulation.sim_command`) runs the daemon on the simulated exo for a given
time, on a treadmill or a route, faster than real time by default, and prints a summary; its
arguments are added to the parser only when ``sim`` is asked for, so that ``run`` on the
``can`` backend never imports the simulation.

Both share one start-up (:func:`serve`): signal handlers first, so SIGTERM or SIGINT at
any moment of start-up is a clean stop; then the config, the motors and the loop, the Zenoh
node, the systemd watchdog and ``READY=1``; on the way out torque ramps to zero, zero is
sent and the motors leave motor mode.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from exo_daemon import treadmill_cli
from exo_daemon.assembly import build_daemon
from exo_daemon.control.clock import SimClock
from exo_daemon.control.loop import LoopStats
from exo_daemon.control.observers import Observer, StopAfterDistance
from exo_daemon.control.profile_limits import Admitted
from exo_daemon.control.profile_table import ProfileTable
from exo_daemon.control.table_file import ProfileTables, load_tables
from exo_daemon.fault_log import FaultLog
from exo_daemon.motors.backend import MotorBackend, open_motors
from exo_daemon.motors.bus import BusUnavailable
from exo_daemon.network.node import DaemonNode
from exo_daemon.settings import ExoConfig, load_exo_config
from exo_daemon.stop_signals import StopRequested, StopSignals
from exo_daemon.systemd_notify import HealthWatchdog, sd_notify
from exo_protocol import wire
from exo_protocol.arguments import device_id, integer, number
from exo_protocol.config_loader import ConfigError, build, config_file, file_to_write, to_dict
from exo_protocol.zenoh_session import ZenohUnavailable

if TYPE_CHECKING:
    from exo_protocol.recording.recorder import Recorder

log = logging.getLogger("exo")
#: `exo daemon run`'s exit status for a config error (EX_CONFIG of sysexits.h); the systemd
#: unit does not restart on it (RestartPreventExitStatus=)
CONFIG_ERROR_EXIT = 78
STALL_TEST_S = 5.0  # s the loop stops for on SIGUSR1 (safety.stall_test_signal): beyond the unit's WatchdogSec


@dataclass
class RunPlan:
    """What one daemon run does (the part that differs between ``run`` and ``sim``)."""

    cfg: ExoConfig
    table: ProfileTable
    table_path: Path
    mode: str  # the profile mode it starts in: off / table
    assist: bool  # ask for assistance at start (sim) or wait to be asked (run)
    network: bool
    duration_s: float | None  # None: until stopped
    trial: Admitted | None = None
    walked: Callable[[], float] | None = None  # m the wearer has walked (a simulated wearer's); None: not known
    until_m: float | None = None  # stop once walked() reaches this (m)
    observers: list[Observer] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)  # problems found at start, published in the status
    tables: ProfileTables | None = None  # every wearer's table (``table`` is the one that assists)
    record: Path | None = None  # an MCAP file the node's streams are recorded to, on this machine
    record_each_run: bool = False  # record names network.record_every_run's file: made exclusively, another name if taken
    queryables: dict[str, Callable[[bytes | None], bytes]] = field(default_factory=dict)  # more commands, by key under exo/<device>/


def describe(plan: RunPlan, motors: MotorBackend, node: DaemonNode | None) -> str:
    """The one line the daemon prints when it is ready."""
    cfg, clk = plan.cfg, motors.clock
    clock = "real time" if clk.realtime else "simulated time" + (f" x{clk.pace:g}" if isinstance(clk, SimClock) and clk.pace else "")
    net = f", Zenoh device '{cfg.device_id}' on {', '.join(cfg.network.listen + cfg.network.connect)}" if node else ""
    span = "until stopped" if plan.duration_s is None else f"{plan.duration_s:g} s"
    start = f"starting {plan.mode}" if len(plan.table) else f"starting {plan.mode}, NO TABLE (no assistance at any speed until one is set)"
    rec = getattr(node, "recorder", None)
    recording = f", recording to {rec.path}" if rec is not None else ""
    return f"exo daemon: {motors.describe()}, {span} {clock}, {start}{net}{recording}"


@dataclass(frozen=True)
class RunResult:
    stats: LoopStats
    wall_s: float  # s, the loop's wall time
    walked_m: float  # m the wearer walked (``plan.walked``; NaN if not known)


def serve(plan: RunPlan, stop: StopSignals, motors: MotorBackend) -> RunResult:
    """Build the daemon on ``motors`` (closed on the way out), serve until the plan's end or a
    signal, shut down safely."""
    with build_daemon(plan.cfg, plan.table, motors, observers=plan.observers, mode=plan.mode) as dm:
        if plan.trial is not None:
            dm.profile.set_trial(plan.trial)
        if plan.until_m is not None and plan.walked is not None:
            dm.loop.observers.append(StopAfterDistance(plan.walked, dm.loop.request_stop, plan.until_m))
        stop.attach(dm.loop)
        if plan.cfg.safety.stall_test_signal:
            loop = dm.loop
            signal.signal(signal.SIGUSR1, lambda *_: loop.request_stall(STALL_TEST_S))
        node = None
        if plan.network:
            node = DaemonNode(plan.cfg, dm.loop, dm.profile, plan.table_path, plan.warnings, plan.tables, plan.queryables).start()
        try:
            recorder = _start_recorder(plan, node)
        except BaseException:
            if node is not None:  # an open Zenoh session would hang the process at exit
                node.close()
            raise
        watchdog = HealthWatchdog(lambda: dm.loop.health_tick).start()
        faults = FaultLog(dm.loop.supervisor.notes).start()
        try:
            if plan.assist:
                dm.loop.supervisor.request_assist()
            print(describe(plan, motors, node), flush=True)
            sd_notify("READY=1")
            t0 = time.perf_counter()
            stats = dm.loop.run(plan.duration_s)
            wall = time.perf_counter() - t0
        finally:
            sd_notify("STOPPING=1")
            watchdog.stop()
            faults.stop()
            if node is not None:
                node.close()
            if recorder is not None:
                recorder.close()
                if recorder.stopped:
                    print(f"warning: {recorder.stopped}; the daemon went on assisting without it", file=sys.stderr, flush=True)
        walked = plan.walked() if plan.walked is not None else math.nan
    return RunResult(stats, wall, walked)


def run_recording(cfg: ExoConfig, now: float | None = None) -> Path | None:
    """The file ``network.record_every_run`` records this run into, in ``recordings_folder``:
    ``<device_id>-<UTC start, YYYYmmddTHHMMSSZ>.mcap``; None when the setting is off. The file
    is made exclusively when the recording starts: a name already taken (another run in the
    same second, or a link) gets ``-2``, ``-3``, ... (:func:`_start_recorder`)."""
    net = cfg.network
    if not net.record_every_run or net.recordings_folder is None:
        return None
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(time.time() if now is None else now))
    return Path(net.recordings_folder) / f"{cfg.device_id}-{stamp}.mcap"


#: names tried for one run's recording before giving up (``-2`` ... ``-99``)
NAMES_TRIED = 99


def start_recording(path: Path, meta: dict[str, str], each_run: bool) -> Recorder:
    """The on-exo recorder, started on ``path``; with ``each_run`` (``network.record_every_run``)
    the file is made exclusively, and a name already taken (another run's file, a link, which
    is never followed) gives way to ``-2``, ``-3``, ... ``OSError`` if it cannot start."""
    from exo_protocol.recording.recorder import Recorder

    for n in range(1, NAMES_TRIED + 1 if each_run else 2):
        name = path if n == 1 else path.with_name(f"{path.stem}-{n}{path.suffix}")
        rec = Recorder(name, compression="lz4", metadata=meta, exclusive=each_run)
        try:
            return rec.start()
        except FileExistsError:  # exclusive: taken, the next name
            continue
    raise OSError(f"{path.parent}: {path.name} and the next {NAMES_TRIED - 1} names are taken")


def _start_recorder(plan: RunPlan, node: DaemonNode | None) -> Recorder | None:
    """The optional on-exo recording: everything the node publishes, to ``plan.record``.

    A recording is never worth the assistance: a file that cannot be written (a full disk, a
    folder that cannot be made) is a warning, in the status too, and the daemon runs without
    it; one that fails later stops by itself and says so in the status events."""
    if plan.record is None or node is None:
        return None
    net = plan.cfg.network
    if plan.record_each_run and (net.recordings_keep_mb is not None or net.recordings_min_free_mb > 0):
        _keep_folder_within(plan.record.parent, plan.cfg.device_id, net.recordings_keep_mb, net.recordings_min_free_mb, node)
    try:
        rec = start_recording(plan.record, {"device_id": plan.cfg.device_id, "recorded_on": "exo"}, plan.record_each_run)
    except OSError as err:
        key = " (network.recordings_folder)" if plan.record_each_run else ""
        why = f"the on-exo recording{key}: {err}; the daemon runs without recording"
        print(f"warning: {why}", file=sys.stderr, flush=True)
        node.warnings.append(why[: wire.MAX_TEXT])
        return None
    rec.on_stop = node.event
    node.recorder = rec
    return rec


def _keep_folder_within(folder: Path, device_id: str, keep_mb: float | None, min_free_mb: float, node: DaemonNode) -> None:
    """This exo's oldest run recordings removed beyond ``keep_mb`` (``network.recordings_keep_mb``)
    and until the disk has ``min_free_mb`` free (``recordings_min_free_mb``): each named on a
    line with its reason, their count in the status's warnings (the panel shows it). Nothing
    here stops the run: a folder that cannot be read, or a disk still short of room, is a
    warning, and the run records anyway."""
    from exo_daemon.network.recordings_quota import MB, prune_recordings

    size = "" if keep_mb is None else f"network.recordings_keep_mb ({keep_mb:g} MB)"
    room = f"network.recordings_min_free_mb ({min_free_mb:g} MB)" if min_free_mb > 0 else ""
    settings = " and ".join(s for s in (size, room) if s)
    try:
        done = prune_recordings(folder, device_id, keep_mb, min_free_mb)
    except Exception as err:  # noqa: BLE001 - a recording is never worth the assistance
        why = f"the recordings folder {folder} cannot be kept within {settings}: {getattr(err, 'strerror', None) or err}"
        print(f"warning: {why}", file=sys.stderr, flush=True)
        node.warnings.append(why[: wire.MAX_TEXT])
        return
    reasons = {
        "size": f"the oldest beyond {size}",
        "room": f"the oldest, to leave {min_free_mb:g} MB free on the disk (network.recordings_min_free_mb)",
    }
    for r in done.removed:
        print(f"recordings: removed {r.name} ({r.size / MB:.1f} MB), {reasons[r.why]}", flush=True)
    if done.removed:
        mb = sum(r.size for r in done.removed) / MB
        node.warnings.append(f"removed {len(done.removed)} old run recording(s), {mb:.1f} MB, to keep within {settings}"[: wire.MAX_TEXT])
    if done.short and done.free is not None:
        rest = "none of this exo's run recordings is left to remove" if not done.left else f"{done.left} could not be removed"
        why = (
            f"the disk holding {folder} had {done.free / MB:.0f} MB free, less than network.recordings_min_free_mb"
            f" ({min_free_mb:g} MB), and {rest}"
        )
        print(f"warning: {why}; the run records anyway", file=sys.stderr, flush=True)
        node.warnings.append(why[: wire.MAX_TEXT])


# --- configuration ---------------------------------------------------------------------------
def config_paths(config: Path | None) -> tuple[Path, Path]:
    """``(exo.yaml, profiles.yaml)`` from ``--config`` (a folder, or an exo.yaml beside its
    profiles.yaml), else where :func:`exo_protocol.config_loader.config_file` finds them (the
    table is also where the daemon saves it)."""
    if config is None:
        return config_file("exo.yaml"), config_file("profiles.yaml")
    folder = config
    if not config.is_dir():
        if not config.exists():
            raise ConfigError(str(config), "no such file or folder")
        return config, config.parent / "profiles.yaml"
    exo = folder / "exo.yaml"
    if not exo.exists():
        raise ConfigError(str(folder), "holds no exo.yaml: name the config folder (as /etc/exo-pbbo) or an exo.yaml file")
    return exo, folder / "profiles.yaml"


def with_overrides(cfg: ExoConfig, args: argparse.Namespace) -> ExoConfig:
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


# --- the commands ----------------------------------------------------------------------------
def cmd_run(args: argparse.Namespace, stop: StopSignals) -> int:
    """What the systemd unit starts: the daemon as configured, until SIGTERM."""
    exo_yaml, profiles = config_paths(args.config)
    cfg = with_overrides(load_exo_config(exo_yaml), args)
    loaded = load_tables(profiles, cfg.safe_bounds, cfg.actuator.peak_torque)  # never stops the start: falls back
    mode, warnings = args.mode, []
    if loaded.problem is not None:
        print(f"warning: {loaded.problem}; starting with assistance off", file=sys.stderr, flush=True)
        mode, warnings = "off", [loaded.problem]
    elif not len(loaded.tables.active()):
        whose = f"wearer {loaded.tables.selected}'s nor the default table" if loaded.tables.selected else "the default table"
        why = f"no table: {profiles.name} has no rows in {whose}, so there is no assistance at any speed until one is set (table_set)"
        if mode == "table":
            why += "; --mode table asked for: starting with assistance off (no torque) instead"
            mode = "off"
        print(f"warning: {why}", file=sys.stderr, flush=True)
        warnings = [why]
    each_run = run_recording(cfg)
    if args.record is not None and each_run is not None:
        print(
            f"note: --record {args.record} records this run; network.record_every_run's folder"
            f" {cfg.network.recordings_folder} gets no file of it",
            flush=True,
        )
    plan = RunPlan(
        cfg,
        loaded.tables.active(),
        profiles,
        mode=mode,
        assist=False,
        network=cfg.network.enabled,
        duration_s=None,
        record=args.record if args.record is not None else each_run,
        record_each_run=args.record is None and each_run is not None,
    )
    plan.warnings, plan.tables = warnings, loaded.tables
    if args.record is not None and not cfg.network.enabled:
        raise ValueError("--record records what the Zenoh node publishes: it needs network.enabled: true")
    if stop.requested:
        return 0
    try:
        with stop.interruptible():  # a motors' server that does not answer must not hold up a stop
            motors = open_motors(cfg)
    except StopRequested:
        print(f"stopped ({stop.requested}) while opening the motors' bus: nothing was sent", flush=True)
        return 0
    serve(plan, stop, motors)
    print("shutdown complete: torque ramped to zero, zero sent, motors out of motor mode", flush=True)
    return 0


def positive_finite(name: str, value: float | None, allow_zero: bool = False) -> None:
    """A ``ValueError`` naming the option unless ``value`` is None or a finite number > 0 (>= 0 with ``allow_zero``)."""
    if value is None:
        return
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise ValueError(f"{name} must be a finite number {'>= 0' if allow_zero else '> 0'}, got {value}")


def cmd_calibrate(args: argparse.Namespace, _stop: StopSignals) -> int:
    """Fit the speed model from ``cycle_time_s,speed_mps`` pairs (and, from a recording's six
    columns, the slope's figures; the fused model with ``--fusion``), or record rows from a running daemon."""
    from exo_daemon.gait.speed_calibration import CalibrationRefused, fit, read_pairs, report, write_gait_keys
    from exo_protocol.config_loader import read_config_text

    if args.record:
        return record_cycle_times(args)
    if args.pairs is None:
        raise ValueError("name the pairs file: `exo daemon calibrate pairs.csv` (or record some with --record --speed V)")
    try:
        text = read_config_text(args.pairs)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    from exo_daemon.gait.fusion_calibration import fit_fusion, fit_slope, flat_pairs, read_rows, report_fusion, report_slope

    rows, not_rows = None, None
    try:
        rows = read_rows(text, str(args.pairs))
    except CalibrationRefused as err:  # two-column pairs: the speed model's alone
        not_rows = err
    try:
        f = fit((flat_pairs(rows) if rows else []) or read_pairs(text, str(args.pairs)))
    except CalibrationRefused as err:
        print(f"cannot fit the speed model: {err}", file=sys.stderr)
        return 2
    print(report(f))
    values: dict[str, float | bool] = {"speed_a": f.a, "speed_b": f.b, "speed_k": f.k}
    a, b, k = f.a, f.b, f.k
    if args.keep_speed_model:  # the configured A, B, K stay; the fused model is fitted on them
        from exo_daemon.settings import load_exo_config

        g = load_exo_config(config_paths(args.config)[0]).gait
        a, b, k = g.speed_a, g.speed_b, g.speed_k
        values = {}
        print(f"keeping the configured speed model (A {a:g}, B {b:g}, K {k:g})")
    if args.fusion:
        try:
            if rows is None:
                raise not_rows or CalibrationRefused("no rows")
            ff = fit_fusion(rows, a, b, k)
        except CalibrationRefused as err:
            print(f"cannot fit the fused speed model: {err}", file=sys.stderr)
            return 2
        print(report_fusion(ff))
        values.update(ff.keys())
    elif rows:  # a recording's six columns: the mean hip angle's figures for the slope (exo_daemon.gait.slope)
        try:
            sf = fit_slope(rows, a, b, k)
        except CalibrationRefused as err:
            print(f"cannot fit the slope's figures: {err}", file=sys.stderr)
            return 2
        print("the slope's figures (gait.slope_correction):\n" + report_slope(sf))
        values.update(sf.keys())
    if args.write:
        source = config_paths(args.config)[0]  # what this command read
        exo_yaml = source if args.config is not None else file_to_write("exo.yaml")
        write_gait_keys(exo_yaml, values, source=source)
        print(f"wrote gait.{', '.join(values)} into {exo_yaml} (its comments kept); restart the daemon to use them")
        if args.config is None and not os.environ.get("EXO_CONFIG_DIR"):
            print("(the daemon under systemd reads /etc/exo-pbbo: there, run this with --config /etc/exo-pbbo)")
    else:
        shown = "\n".join(f"{k}: {v:.4f}" if not isinstance(v, bool) else f"{k}: {str(v).lower()}" for k, v in values.items())
        print(f"# for exo.yaml under 'gait:' (or run again with --write)\n{shown}")
    return 0


def record_cycle_times(args: argparse.Namespace) -> int:
    """Append ``--strides`` cycle times (s) of a running daemon, at treadmill speed ``--speed``, to the pairs file."""
    import zenoh

    from exo_protocol import wire
    from exo_protocol.zenoh_session import is_alive, open_zenoh

    if args.speed is None or not math.isfinite(args.speed) or args.speed <= 0:
        raise ValueError("--record needs the treadmill's speed: --speed V (m/s, > 0)")
    from exo_daemon.gait.speed_calibration import walk_problem

    if why := walk_problem(None, args.speed):
        raise ValueError(f"--speed {args.speed:g}: {why}")
    if args.pairs is None:
        raise ValueError("--record needs the pairs file to append to")
    if args.grade is not None and not (math.isfinite(args.grade) and abs(args.grade) <= 0.3):
        raise ValueError(f"--grade must be a finite rise / run within +/-0.3, got {args.grade}")
    grade = args.grade or 0.0
    seen: list[float] = []
    last: list[float | None] = [None]
    series: dict[str, list[float]] = {k: [] for k in ("t", "q_l", "q_r", "qd_l", "qd_r")}  # the hip angles, for the features

    def on_telemetry(sample: zenoh.Sample) -> None:
        try:
            msg = wire.decode_as(sample.payload.to_bytes(), wire.Telemetry)
        except wire.ProtocolError:
            return
        if "cycle_time" not in msg.columns:
            return
        j = msg.columns.index("cycle_time")
        cols = [msg.columns.index(k) if k in msg.columns else None for k in series]
        for row in msg.rows:
            ct = row[j]
            if ct is not None and ct != last[0]:  # the estimate moves at each gait event
                last[0] = ct
                seen.append(ct)
            vals = [row[c] if c is not None else None for c in cols]
            if len(seen) > args.settle and all(isinstance(v, (int, float)) for v in vals):
                for key, v in zip(series, vals):
                    series[key].append(float(v))  # type: ignore[arg-type]  # checked just above

    keys = wire.keys(args.device_id or "exo1")
    with open_zenoh("client", [], args.connect or ["tcp/127.0.0.1:7447"], False, 3000, None) as z:
        if not is_alive(z, keys.alive, 3.0):
            raise ValueError(f"no daemon '{args.device_id or 'exo1'}' answers: is `exo daemon run` up, is --connect right?")
        sub = z.declare_subscriber(keys.telemetry, on_telemetry)
        deadline = time.monotonic() + args.timeout
        print(f"recording {args.strides} strides at {args.speed:g} m/s (the first {args.settle} skipped) ...", flush=True)
        while len(seen) < args.strides + args.settle and time.monotonic() < deadline:
            time.sleep(0.1)
        sub.undeclare()
    got = seen[args.settle : args.settle + args.strides]
    if len(got) < args.strides:
        print(f"error: only {len(got)} strides in {args.timeout:g} s: is the wearer walking and the daemon assisting?", file=sys.stderr)
        return 3
    from exo_daemon.gait.fusion_calibration import HEADER, stride_rows
    from exo_daemon.settings import load_exo_config

    exo_yaml, _ = config_paths(args.config)
    g = load_exo_config(exo_yaml).gait
    q = {"left": series["q_l"], "right": series["q_r"]}
    qd = {"left": series["qd_l"], "right": series["qd_r"]}
    rows = stride_rows(series["t"], q, qd, g, args.speed, grade)
    new = not args.pairs.exists()
    with args.pairs.open("a") as f:
        if new:
            f.write(HEADER + "\n")
        if rows:  # one row per cycle feature (two per cycle and leg): the speed model's pairs and the fused model's features
            f.writelines(",".join(f"{x:.5f}" for x in r) + "\n" for r in rows)
        else:  # no hip angles in the telemetry: the speed model's pairs alone
            f.writelines(f"{ct:.4f},{args.speed:g}\n" for ct in got)
    n = len(rows) or len(got)
    print(
        f"appended {len(got)} pairs at {args.speed:g} m/s to {args.pairs} (mean cycle {sum(got) / len(got):.3f} s;"
        f" {n} rows, grade {grade:+g})"
    )
    return 0


def parser(with_sim: bool = True) -> argparse.ArgumentParser:
    """``exo daemon``'s parser; ``with_sim``: with the arguments of ``sim`` (they import the simulation)."""
    ap = argparse.ArgumentParser(prog="exo daemon", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-v", "--verbose", action="store_true")
    sub = ap.add_subparsers(dest="cmd", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--config", type=Path, default=None, help="config folder (exo.yaml, profiles.yaml) or an exo.yaml; default $EXO_CONFIG_DIR"
        )
        p.add_argument("--listen", action="append", default=None, help="Zenoh endpoint to listen on (repeatable; overrides exo.yaml)")
        p.add_argument("--connect", action="append", default=None, help="Zenoh endpoint to connect to (repeatable)")
        p.add_argument("--device-id", type=device_id, default=None, help="overrides device_id")

    run = sub.add_parser("run", help="the daemon as configured, with Zenoh, until SIGTERM: what systemd starts")
    common(run)
    run.add_argument("--record", type=Path, default=None, help="also record every stream to this MCAP file on the exo's own disk")
    run.add_argument(
        "--mode", choices=["off", "table"], default="off", help="start with no torque (off, default) or the speed-adaptive table"
    )
    run.set_defaults(func=cmd_run)
    sim = sub.add_parser("sim", help="the daemon on the simulated exo for a while, then a summary")
    common(sim)
    if with_sim:
        from exo_daemon.simulation.sim_command import add_arguments

        add_arguments(sim)
    cal = sub.add_parser("calibrate", help="fit the speed model from (cycle time, speed) pairs, or record them from a running daemon")
    cal.add_argument(
        "pairs", type=Path, nargs="?", default=None, help="CSV from --record (six columns, appended to) or cycle_time_s,speed_mps pairs"
    )
    cal.add_argument(
        "--write",
        action="store_true",
        help="write what was fitted into exo.yaml, comments kept (A, B, K; from a recording also hip_flat_mean_rad,"
        " slope_mean_rad_per_grade, slope_cadence_*)",
    )
    cal.add_argument("--config", type=Path, default=None, help="config folder or exo.yaml for --write (default $EXO_CONFIG_DIR)")
    cal.add_argument("--record", action="store_true", help="record cycle times of a running daemon at --speed into the pairs file")
    cal.add_argument("--speed", type=float, default=None, help="with --record: the treadmill's speed, m/s")
    cal.add_argument("--grade", type=float, default=None, help="with --record: the treadmill's grade, rise / run (+ uphill; default 0)")
    cal.add_argument("--fusion", action="store_true", help="fit the fused speed model too (gait.fusion_*, range_*, slope_speed_*)")
    cal.add_argument(
        "--keep-speed-model", action="store_true", help="with --fusion: fit on the configured speed_a/b/k and leave them as they are"
    )
    cal.add_argument("--strides", type=integer(ge=1, le=10_000), default=20, help="with --record: strides to record")
    cal.add_argument("--settle", type=integer(ge=0, le=999), default=3, help="with --record: strides skipped first (the estimate settles)")
    cal.add_argument("--timeout", type=number(gt=0, le=86_400), default=120.0, help="with --record: s to wait for the strides")
    cal.add_argument("--connect", action="append", default=None, help="with --record: the daemon's endpoint (default tcp/127.0.0.1:7447)")
    cal.add_argument("--device-id", type=device_id, default=None)
    cal.set_defaults(func=cmd_calibrate)
    treadmill_cli.add_parser(sub)
    return ap


def main(argv: list[str] | None = None, stop: StopSignals | None = None) -> int:
    """``exo daemon``; ``stop``: handlers the caller installed already (else installed here, first)."""
    stop = stop or StopSignals().install()
    argv = sys.argv[1:] if argv is None else argv
    # No option of `exo daemon` takes a value: the first word that is not an option is the subcommand.
    args = parser(with_sim=next((a for a in argv if not a.startswith("-")), None) == "sim").parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(asctime)s %(name)s %(message)s")
    try:
        return int(args.func(args, stop))
    except ConfigError as err:
        print(f"config error: {err}", file=sys.stderr)
        # `run` is what systemd starts: a config error has its own status, which the unit's
        # RestartPreventExitStatus= names, so that a bad file does not restart in a loop
        return CONFIG_ERROR_EXIT if args.cmd == "run" else 2
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except BusUnavailable as err:  # systemd restarts the unit: the bus may come up
        print(f"error: {err}", file=sys.stderr)
        return 1
    except ZenohUnavailable as err:
        print(f"error: {err}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    raise SystemExit(main())

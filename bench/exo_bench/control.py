"""Control benchmark on the simulated exo: ``exo bench control`` prints its figures.

1. Real time at the configured rate (1 kHz) for ``--realtime-s`` seconds: tick compute
   time median and p99, deadline misses, CAN frames/s and bus load; the simulated motors
   run in their own process (``simulation.realtime_motors``, ``realtime_transport``).
   Beside it, the machine's own floor: an empty loop with the same period, busy time and
   real-time settings for ``--floor-s`` seconds (:mod:`exo_bench.deadline_floor`), run in
   the gaps of ``--windows`` alternating windows so that both meet the same host noise.
   ``--cpu-split`` (default on >= 2 cores) puts the control thread on CPU 0 and the motors'
   process on the others, as an isolated core would on the SBC.
2. Simulated treadmill at 0.6, 1.0 and 1.4 m/s: RMSE of the NDOB estimate and of the
   true interaction torque against the desired torque, speed-estimate RMSE.
3. The outdoor route (slow / normal / fast): strides until the speed estimate follows
   each change of pace (within ``--follow-tol`` m/s).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from exo_bench.deadline_floor import measure_floor
from exo_bench.host_steal import StealMeter
from exo_bench.realtime_setup import add_realtime_arguments, other_cpus, place_motors
from exo_daemon.assembly import build_daemon
from exo_daemon.control.observers import StopAfterDistance
from exo_daemon.control.profile_table import ProfileTable
from exo_daemon.control.run_summary import RunSummary
from exo_daemon.control.table_file import load_profile_table
from exo_daemon.settings import ExoConfig, load_exo_config
from exo_daemon.simulation.backend import SimulatedMotors
from exo_daemon.simulation.simulated_exo import SimulatedExo
from exo_daemon.simulation.walker import OutdoorRoute, Treadmill
from exo_protocol.config_loader import build, to_dict

# Bits of an 8-byte standard data frame: 111 + worst-case stuffing share (~15 %) + 3 interframe.
BITS_PER_FRAME = 130


def _causes(fig: dict) -> str:
    """How many of ``fig``'s misses started late and how many overran, and the latest start
    (see exo_daemon.control.clock.DeadlineSchedule)."""
    over = fig["deadline_misses"] - fig["late_starts"]
    return (
        f"{fig['late_starts']} started more than half a period late (the thread was not running),"
        f" {over} started on time and overran; the latest start {fig['max_late_us']:.0f} us after its deadline"
    )


OVERRUN_PARTS = ("late", "read", "control", "send", "fit", "publish", "after")


def _overrun_line(ticks: list[dict]) -> str:
    """Which part of each overrun tick took longest (exo_daemon.control.loop.OverrunTick), and how long."""
    if not ticks:
        return "overruns: none"
    longest = [max(OVERRUN_PARTS, key=lambda k: o[k]) for o in ticks]
    counts = ", ".join(f"{k} {longest.count(k)}" for k in OVERRUN_PARTS if longest.count(k))
    worst = sorted(o[k] for o, k in zip(ticks, longest))
    return (
        f"overruns by their longest part ({len(ticks)}; late: start under half a period late, read: replies,"
        f" control: the law in Python, send: commands, fit: a stride fit, publish: sample and observers,"
        f" after: past the tick's work): {counts};"
        f" that part took median {1e6 * worst[len(worst) // 2]:.0f} us, max {1e6 * worst[-1]:.0f} us"
    )


def _steal_line(rt: dict, floor: dict) -> str:
    """The host's steal on the control CPUs during the daemon's and the floor's windows."""
    cpus = rt["steal_cpus"]
    where = "every CPU" if cpus == "all" else f"CPU {cpus}"
    if math.isnan(rt["steal_s"]):  # no /proc/stat
        return f"hypervisor steal on {where}: not readable here"
    return (
        f"hypervisor steal on {where} (the host ran something else; 10 ms resolution): daemon"
        f" {1e3 * rt['steal_s']:.0f} ms in {rt['seconds']:.0f} s ({100 * rt['steal_s'] / rt['seconds']:.2f} %),"
        f" floor {1e3 * floor['steal_s']:.0f} ms in {floor['seconds']:.0f} s ({100 * floor['steal_s'] / max(floor['seconds'], 1e-9):.2f} %)"
    )


def realtime_window(cfg, table, seconds: float, motors_cpus: set[int] | None, steal: StealMeter) -> tuple[RunSummary, dict]:
    """One real-time run of ``seconds`` on a fresh daemon: its summary and its counts
    (``steal_s``: the host's steal on ``steal``'s CPUs during the run)."""
    summary = RunSummary(settle_s=1.0)
    with build_daemon(cfg, table, SimulatedMotors(cfg, Treadmill(1.0), realtime=True), observers=[summary]) as dm:
        place_motors(dm, motors_cpus)
        dm.loop.supervisor.request_assist()
        steal.lap()
        t0 = time.perf_counter()
        stats = dm.loop.run(seconds)
        wall = time.perf_counter() - t0
        stolen = steal.lap()
        h = dm.driver.health
        counts = {
            "seconds": wall,
            "ticks": stats.ticks,
            "misses": stats.deadline_misses,
            "late_starts": stats.late_starts,
            "max_late_s": stats.max_late_s,
            "frames": h.frames_sent + h.frames_received,
            "steal_s": stolen,
            "overrun_ticks": [asdict(o) for o in stats.overrun_ticks],
        }
    return summary, counts


def realtime_run(cfg, table, seconds: float, floor_s: float, windows: int, motors_cpus: set[int] | None) -> tuple[dict, dict]:
    """``windows`` alternating windows: the daemon for ``seconds / windows``, then the empty
    floor loop (same period, busy time and real-time settings) for ``floor_s / windows``, so
    both see the same stretch of the host's noise. Returns (daemon figures, floor figures),
    each with the hypervisor's steal on the control thread's CPUs (:mod:`exo_bench.host_steal`)."""
    total = RunSummary()
    ticks = misses = late = frames = 0
    wall = max_late = steal_s = 0.0
    floor: dict[str, Any] = {
        "ticks": 0,
        "deadline_misses": 0,
        "late_starts": 0,
        "max_late_us": 0.0,
        "seconds": 0.0,
        "steal_s": 0.0,
        "windows": [],
    }
    work: list[float] = []
    overruns: list[dict] = []
    c = cfg.control
    steal = StealMeter(c.cpu_affinity)
    for w in range(windows):
        summary, n = realtime_window(cfg, table, seconds / windows, motors_cpus, steal)
        steal_s += n["steal_s"]
        overruns.extend(n["overrun_ticks"])
        total.absorb(summary)
        ticks, misses, frames, wall = ticks + n["ticks"], misses + n["misses"], frames + n["frames"], wall + n["seconds"]
        late, max_late = late + n["late_starts"], max(max_late, n["max_late_s"])
        busy = summary.figures()["tick_compute_us_median"] * 1e-6
        steal.lap()
        t0 = time.perf_counter()
        f = measure_floor(1.0 / c.rate_hz, busy, floor_s / windows, c.realtime_priority, c.cpu_affinity, c.cpu_latency_us)
        floor["seconds"] += time.perf_counter() - t0
        f_steal = steal.lap()
        floor["steal_s"] += f_steal
        floor["ticks"] += f["ticks"]
        floor["deadline_misses"] += f["deadline_misses"]
        floor["late_starts"] += f["late_starts"]
        floor["max_late_us"] = max(floor["max_late_us"], f["max_late_us"])
        work.extend(f.pop("work_s"))
        win = {
            "daemon": [n["misses"], n["ticks"], n["late_starts"]],
            "floor": [f["deadline_misses"], f["ticks"], f["late_starts"]],
            "steal_ms": [round(1e3 * n["steal_s"]), round(1e3 * f_steal)],
        }
        floor["windows"].append(win)
        print(
            f"  window {w + 1}/{windows}: misses (of ticks, of which late starts) daemon {win['daemon']}, floor {win['floor']};"
            f" host steal (ms) daemon {win['steal_ms'][0]}, floor {win['steal_ms'][1]}",
            file=sys.stderr,
            flush=True,
        )
    floor["deadline_miss_pct"] = 100.0 * floor["deadline_misses"] / max(floor["ticks"], 1)
    work_us = np.array(work) * 1e6 if work else np.full(1, np.nan)
    floor["work_us_median"], floor["work_us_p99"] = float(np.median(work_us)), float(np.percentile(work_us, 99))
    fig = total.figures()
    fps = frames / wall
    rt = {
        "seconds": wall,
        "windows": windows,
        "ticks": ticks,
        "deadline_misses": misses,
        "deadline_miss_pct": 100.0 * misses / max(ticks, 1),
        "late_starts": late,
        "max_late_us": 1e6 * max_late,
        "steal_s": steal_s,
        "overrun_ticks": overruns,
        "steal_cpus": list(c.cpu_affinity) or "all",
        "tick_compute_us_median": fig["tick_compute_us_median"],
        "tick_compute_us_p99": fig["tick_compute_us_p99"],
        "tick_compute_us_max": fig["tick_compute_us_max"],
        "event_ticks": fig["event_ticks"],
        "event_tick_compute_us_median": fig["event_tick_compute_us_median"],
        "event_tick_compute_us_max": fig["event_tick_compute_us_max"],
        "can_frames_per_s": fps,
        "bus_load_pct": 100.0 * fps * BITS_PER_FRAME / cfg.can.bitrate,
        "rmse_true_vs_desired_nm": fig["rmse_true_vs_desired_nm"],
        "faults": fig["faults"],
        "transport": cfg.simulation.realtime_transport,
        "cpu_affinity": list(c.cpu_affinity),
        "cpu_latency_us": c.cpu_latency_us,
    }
    return rt, floor


def treadmill_run(cfg, table, speed: float, seconds: float) -> dict:
    summary = RunSummary(settle_s=5.0)
    with build_daemon(cfg, table, SimulatedMotors(cfg, Treadmill(speed)), observers=[summary]) as dm:
        dm.loop.supervisor.request_assist()
        dm.loop.run(seconds)
    return summary.figures() | {"speed_mps": speed}


class _SpeedTrace:
    """Keeps only (time, speed estimate) per tick: a route run is a million ticks."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.speed: list[float] = []

    def offer(self, s) -> None:
        self.t.append(s.t)
        self.speed.append(np.nan if s.speed is None else s.speed)


def route_run(cfg, table, route_m: float, tol: float) -> dict:
    rec = _SpeedTrace()
    with build_daemon(cfg, table, SimulatedMotors(cfg, OutdoorRoute(route_m)), observers=[rec]) as dm:
        dm.loop.supervisor.request_assist()
        sim = dm.motors.sim
        assert isinstance(sim, SimulatedExo)  # simulated time: the motors run in this process
        dm.loop.observers.append(StopAfterDistance(lambda: sim.distance, dm.loop.request_stop, route_m))
        dm.loop.run(route_m / 0.6 * 2)  # a bound: the observer stops it at the end of the route
        starts = list(sim.walker.stride_starts)
        walked = sim.walker.distance
    t = np.array(rec.t)
    est = np.array(rec.speed)
    follows = []
    for i in range(1, len(starts)):
        v_prev, v_new = starts[i - 1][1], starts[i][1]
        if v_new == v_prev:
            continue
        # strides after the change until the estimate is within tol of the new speed
        later = [ts for ts, _ in starts[i + 1 :]][:10]
        n = None
        for k, ts in enumerate(later, start=1):
            j = min(int(np.searchsorted(t, float(ts))), len(t) - 1)
            if abs(est[j] - v_new) <= tol:
                n = k
                break
        follows.append({"from": v_prev, "to": v_new, "strides": n})
    return {"route_m": route_m, "walked_m": walked, "changes": follows}


PARTS = ("realtime", "treadmill", "route")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="exo bench control", description=__doc__)
    ap.add_argument("--realtime-s", type=float, default=60.0)
    ap.add_argument("--floor-s", type=float, default=30.0, help="seconds of the machine-floor loop")
    ap.add_argument("--treadmill-s", type=float, default=40.0)
    ap.add_argument("--set", action="append", default=[], help="override a setting, e.g. gait.speed_estimator=fused")
    ap.add_argument("--route-m", type=float, default=800.0)
    ap.add_argument("--follow-tol", type=float, default=0.05, help="m/s")
    ap.add_argument("--out", type=Path, default=Path("runs/bench"))
    ap.add_argument("--windows", type=int, default=6, help="alternating daemon / floor windows the real-time run is cut into")
    ap.add_argument("--parts", default=",".join(PARTS), help=f"comma-separated parts to run, of {', '.join(PARTS)} (default all)")
    ap.add_argument("--rate-hz", type=float, default=None, help="control.rate_hz (default: the config's); e.g. 500 for a slower board")
    add_realtime_arguments(ap, "control thread on CPU 0, the simulated motors on the other cores (default with >= 2 cores)")
    ap.add_argument("--transport", choices=("datagram", "socketcand"), default=None, help="simulation.realtime_transport")
    ap.add_argument("--cpu-latency-us", type=int, default=None, help="control.cpu_latency_us; -1 makes no request")
    ap.add_argument("--fit-thread", action=argparse.BooleanOptionalAction, default=None, help="control.fit_thread (default: the config's)")
    args = ap.parse_args(argv)
    args.parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    unknown = sorted(set(args.parts) - set(PARTS))
    if unknown:
        ap.error(f"--parts: unknown part {unknown[0]!r} (known: {', '.join(PARTS)})")
    return args


def bench_config(args: argparse.Namespace) -> tuple[ExoConfig, set[int] | None]:
    """The config the benchmark runs (exo.yaml with the command line's real-time settings)
    and the CPUs of the simulated motors (None: not pinned)."""
    d = to_dict(load_exo_config())
    d["control"]["realtime_priority"] = args.rt_priority
    motors_cpus = None
    if args.cpu_split:
        d["control"]["cpu_affinity"] = [0]
        motors_cpus = other_cpus()
    if args.transport:
        d["simulation"]["realtime_transport"] = args.transport
    if args.cpu_latency_us is not None:
        d["control"]["cpu_latency_us"] = None if args.cpu_latency_us < 0 else args.cpu_latency_us
    if args.fit_thread is not None:
        d["control"]["fit_thread"] = args.fit_thread
    if args.rate_hz is not None:
        d["control"]["rate_hz"] = args.rate_hz
    from exo_bench.outdoor import _apply_sets

    return _apply_sets(build(ExoConfig, d), args.set), motors_cpus


def report_realtime(cfg: ExoConfig, table: ProfileTable, args: argparse.Namespace, motors_cpus: set[int] | None) -> dict:
    """Part 1: the real-time run beside the machine's floor; prints its figures."""
    print(
        f"real time, {cfg.control.rate_hz:g} Hz, {args.realtime_s:g} s daemon + {args.floor_s:g} s floor in {args.windows} windows ...",
        file=sys.stderr,
        flush=True,
    )
    rt, floor = realtime_run(cfg, table, args.realtime_s, args.floor_s, max(args.windows, 1), motors_cpus)
    c = cfg.control
    setting = (
        f"SCHED_FIFO {c.realtime_priority}" if c.realtime_priority else "normal priority",
        f"control thread on CPU {c.cpu_affinity}, motors on {sorted(motors_cpus)}" if motors_cpus else "no CPU pinning",
        f"cpu_dma_latency {c.cpu_latency_us} us" if c.cpu_latency_us is not None else "no CPU latency request",
        f"motors over {cfg.simulation.realtime_transport}",
        "stride fits' numpy part in a helper thread" if c.fit_thread else "stride fits in the tick",
    )
    print(f"\nReal time {c.rate_hz:g} Hz ({'; '.join(setting)}):")
    period_us = 1e6 / c.rate_hz
    print(
        f"  daemon {rt['seconds']:.0f} s: tick compute median {rt['tick_compute_us_median']:.0f} us,"
        f" p99 {rt['tick_compute_us_p99']:.0f} us; deadline misses {rt['deadline_misses']} of {rt['ticks']}"
        f" ({rt['deadline_miss_pct']:.3f} %); CAN {rt['can_frames_per_s']:.0f} frames/s, bus load {rt['bus_load_pct']:.1f} %"
    )
    print(
        f"  headroom per tick: period {period_us:.0f} us - p99 compute = {period_us - rt['tick_compute_us_p99']:.0f} us"
        f" ({100 * (1 - rt['tick_compute_us_p99'] / period_us):.0f} % of the period)"
    )
    print(f"  misses by cause: {_causes(rt)}")
    print(f"  {_overrun_line(rt['overrun_ticks'])}")
    print(
        f"  ticks with a gait event ({rt['event_ticks']}): compute median {rt['event_tick_compute_us_median']:.0f} us,"
        f" max {rt['event_tick_compute_us_max']:.0f} us; the slowest tick of all {rt['tick_compute_us_max']:.0f} us"
    )
    ratio = rt["deadline_miss_pct"] / floor["deadline_miss_pct"] if floor["deadline_misses"] else float("inf")
    print(
        f"  machine floor (empty loop, same period, busy time and settings, in the windows between): deadline misses"
        f" {floor['deadline_misses']} of {floor['ticks']} ({floor['deadline_miss_pct']:.3f} %); daemon / floor {ratio:.2f};"
        f" a fixed work of the daemon's median took median {floor['work_us_median']:.0f} us, p99 {floor['work_us_p99']:.0f} us"
    )
    print(f"  floor misses by cause: {_causes(floor)}")
    print(f"  {_steal_line(rt, floor)}")
    return {"realtime": rt, "floor": floor}


def report_treadmill(cfg: ExoConfig, table: ProfileTable, seconds: float) -> list[dict]:
    """Part 2: tracking and speed RMSE on the simulated treadmill at the paper's three speeds."""
    print(f"\n{'treadmill':>10} {'est-des RMSE':>13} {'true-des RMSE':>14} {'est-true RMSE':>14} {'speed RMSE':>11}")
    print("           (Nm, Nm, Nm, m/s; the paper: 0.03 Nm estimate vs desired, 0.01 m/s speed; the default law is chosen")
    print("            on true vs desired, the torque the wearer feels: docs/decisions/outdoor-walks.md)")
    out = []
    for v in (0.6, 1.0, 1.4):
        f = treadmill_run(cfg, table, v, seconds)
        out.append(f)
        print(
            f"{v:>8.1f} m/s {f['rmse_estimate_vs_desired_nm']:>11.3f} {f['rmse_true_vs_desired_nm']:>14.3f}"
            f" {f['rmse_estimate_vs_true_nm']:>14.3f} {f['rmse_speed_mps']:>11.4f}"
        )
    return out


def report_route(cfg: ExoConfig, table: ProfileTable, route_m: float, tol: float) -> dict:
    """Part 3: strides until the speed estimate follows each change of pace on the outdoor route."""
    print(f"\noutdoor route {route_m:g} m (simulated time) ...", file=sys.stderr, flush=True)
    r = route_run(cfg, table, route_m, tol)
    desc = ", ".join(f"{c['from']}->{c['to']} m/s: {c['strides'] if c['strides'] is not None else '>10'}" for c in r["changes"])
    print(f"Outdoor route ({r['walked_m']:.0f} m walked): strides until the estimate is within {tol} m/s of a new pace: {desc}")
    return r


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    cfg, motors_cpus = bench_config(args)
    table = load_profile_table()
    report: dict = {}
    if "realtime" in args.parts:
        report |= report_realtime(cfg, table, args, motors_cpus)
    if "treadmill" in args.parts:
        report["treadmill"] = report_treadmill(cfg, table, args.treadmill_s)
    if "route" in args.parts:
        report["route"] = report_route(cfg, table, args.route_m, args.follow_tol)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_control.json").write_text(json.dumps(report, indent=1))
    print(f"wrote {args.out / 'bench_control.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

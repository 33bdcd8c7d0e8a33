"""Control benchmark on the simulated exo: ``exo bench control`` prints its figures.

1. Real time at the configured rate (1 kHz) for ``--realtime-s`` seconds: tick compute
   time median and p99, deadline misses, CAN frames/s and bus load; the simulated motors
   run in their own process (``simulation.realtime_motors``). Beside it, the machine's
   own floor: an empty loop with the same period and busy time for ``--floor-s`` seconds
   (:mod:`daemon.deadline_floor`).
2. Simulated treadmill at 0.6, 1.0 and 1.4 m/s: RMSE of the NDOB estimate and of the
   true interaction torque against the desired torque, speed-estimate RMSE.
3. The outdoor route (slow / normal / fast): strides until the speed estimate follows
   each change of pace (within ``--follow-tol`` m/s).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from daemon.assembly import build_daemon
from daemon.config_loader import build, to_dict
from daemon.deadline_floor import measure_floor
from daemon.observers import StopAfterDistance
from daemon.run_summary import RunSummary
from daemon.settings import ExoConfig, load_exo_config, load_profile_table
from daemon.sim_walker import OutdoorRoute, Treadmill

# Bits of an 8-byte standard data frame: 111 + worst-case stuffing share (~15 %) + 3 interframe.
BITS_PER_FRAME = 130


def realtime_run(cfg, table, seconds: float) -> dict:
    summary = RunSummary()
    with build_daemon(cfg, table, Treadmill(1.0), realtime=True, observers=[summary]) as dm:
        dm.loop.supervisor.request_assist()
        t0 = time.perf_counter()
        stats = dm.loop.run(seconds)
        wall = time.perf_counter() - t0
        h = dm.driver.health
        frames = h.frames_sent + h.frames_received
    fig = summary.figures()
    fps = frames / wall
    return {
        "seconds": wall,
        "ticks": stats.ticks,
        "deadline_misses": stats.deadline_misses,
        "deadline_miss_pct": 100.0 * stats.deadline_misses / max(stats.ticks, 1),
        "tick_compute_us_median": fig["tick_compute_us_median"],
        "tick_compute_us_p99": fig["tick_compute_us_p99"],
        "can_frames_per_s": fps,
        "bus_load_pct": 100.0 * fps * BITS_PER_FRAME / cfg.can.bitrate,
        "rmse_true_vs_desired_nm": fig["rmse_true_vs_desired_nm"],
        "faults": fig["faults"],
    }


def treadmill_run(cfg, table, speed: float, seconds: float) -> dict:
    summary = RunSummary(settle_s=5.0)
    with build_daemon(cfg, table, Treadmill(speed), observers=[summary]) as dm:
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
    with build_daemon(cfg, table, OutdoorRoute(route_m), observers=[rec]) as dm:
        dm.loop.supervisor.request_assist()
        dm.loop.observers.append(StopAfterDistance(dm, route_m))
        dm.loop.run(route_m / 0.6 * 2)  # a bound: the observer stops it at the end of the route
        starts = list(dm.sim.walker.stride_starts)
        walked = dm.sim.walker.distance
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
            j = min(np.searchsorted(t, ts), len(t) - 1)
            if abs(est[j] - v_new) <= tol:
                n = k
                break
        follows.append({"from": v_prev, "to": v_new, "strides": n})
    return {"route_m": route_m, "walked_m": walked, "changes": follows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo bench control", description=__doc__)
    ap.add_argument("--realtime-s", type=float, default=60.0)
    ap.add_argument("--floor-s", type=float, default=30.0, help="seconds of the machine-floor loop")
    ap.add_argument("--treadmill-s", type=float, default=40.0)
    ap.add_argument("--route-m", type=float, default=800.0)
    ap.add_argument("--follow-tol", type=float, default=0.05, help="m/s")
    ap.add_argument("--out", type=Path, default=Path("runs/bench"))
    ap.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority of the control thread (as on the SBC)")
    args = ap.parse_args(argv)
    d = to_dict(load_exo_config())
    d["control"]["realtime_priority"] = args.rt_priority
    cfg = build(ExoConfig, d)
    table = load_profile_table()
    report: dict = {}
    print(f"real time, {cfg.control.rate_hz:g} Hz, {args.realtime_s:g} s ...", file=sys.stderr, flush=True)
    rt = realtime_run(cfg, table, args.realtime_s)
    report["realtime"] = rt
    print(f"machine floor, {args.floor_s:g} s ...", file=sys.stderr, flush=True)
    floor = measure_floor(1.0 / cfg.control.rate_hz, rt["tick_compute_us_median"] * 1e-6, args.floor_s, args.rt_priority)
    report["floor"] = floor
    print(
        f"\nReal time {cfg.control.rate_hz:g} Hz for {rt['seconds']:.0f} s: tick compute median {rt['tick_compute_us_median']:.0f} us,"
        f" p99 {rt['tick_compute_us_p99']:.0f} us; deadline misses {rt['deadline_misses']} of {rt['ticks']}"
        f" ({rt['deadline_miss_pct']:.3f} %); CAN {rt['can_frames_per_s']:.0f} frames/s, bus load {rt['bus_load_pct']:.1f} %"
    )
    ratio = rt["deadline_miss_pct"] / floor["deadline_miss_pct"] if floor["deadline_misses"] else float("inf")
    print(
        f"Machine floor (empty loop, same period, {rt['tick_compute_us_median']:.0f} us busy): deadline misses"
        f" {floor['deadline_misses']} of {floor['ticks']} ({floor['deadline_miss_pct']:.3f} %); daemon / floor {ratio:.2f}"
    )
    print(f"\n{'treadmill':>10} {'est-des RMSE':>13} {'true-des RMSE':>14} {'speed RMSE':>11}")
    print("           (Nm, Nm, m/s; the paper: 0.03 Nm estimate vs desired, 0.01 m/s speed)")
    report["treadmill"] = []
    for v in (0.6, 1.0, 1.4):
        f = treadmill_run(cfg, table, v, args.treadmill_s)
        report["treadmill"].append(f)
        print(f"{v:>8.1f} m/s {f['rmse_estimate_vs_desired_nm']:>11.3f} {f['rmse_true_vs_desired_nm']:>14.3f} {f['rmse_speed_mps']:>11.4f}")
    print(f"\noutdoor route {args.route_m:g} m (simulated time) ...", file=sys.stderr, flush=True)
    r = route_run(cfg, table, args.route_m, args.follow_tol)
    report["route"] = r
    desc = ", ".join(f"{c['from']}->{c['to']} m/s: {c['strides'] if c['strides'] is not None else '>10'}" for c in r["changes"])
    print(f"Outdoor route ({r['walked_m']:.0f} m walked): strides until the estimate is within {args.follow_tol} m/s of a new pace: {desc}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_control.json").write_text(json.dumps(report, indent=1))
    print(f"wrote {args.out / 'bench_control.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Outdoor-walk benchmark on the simulated exo: ``exo bench outdoor`` prints its figures per route and kind of moment.

Each named route (:func:`exo_daemon.simulation.outdoor_walk.named_route`: park, town, hill,
hilltown, test; and ``demo``, the 800 m slow / normal / fast route ``exo demo`` walks) is
walked once per seed in simulated time, start to end, with the daemon as configured
(``config/exo.yaml``; ``--set section.key=value`` overrides a setting, as ``--set
gait.speed_estimator=cadence``). The simulation's seed is the route's seed. Figures, from the
walker's truth beside the daemon's samples:

* **tracking while walking**: RMS of true minus desired and of estimate minus desired
  interaction torque (Nm, both legs) over ticks with full assistance (the walking gate's
  share 1), in steady strides (normal or turning, not within ``--after-strides`` of a start,
  stop or curb/stumble) and in all assisted ones;
* **speed**: RMS of estimate minus true speed (m/s) over the ticks with full assistance: all,
  flat ground only, the ``--after-strides`` strides after each transition (a start, a change
  of pace by more than 0.05 m/s, a slope's start or end), and on slopes;
* **not walking**: for each stop (the end of the wearer's last stride), the time until the
  command is zero on both legs for good, against one stride time (the last stride's) and
  1 s; the peak command while standing or sitting once that time is over;
* **irregular strides** (curb, stumble, turn, and the stride after each): the largest
  command step in one tick (Nm) and rate (Nm/s), the largest step of the desired torque,
  and the ticks where the limiter's rate bound acted; steady strides' largest step beside;
* **resume**: strides after each start until assistance is whole (share 1), and until any.

Each walk is also drawn (:mod:`exo_pbbo.study.walk_plot`: true and estimated speed, the
assistance's share, true minus desired torque, over the distance) as
``bench_outdoor_<route>_<seed>.png`` beside ``bench_outdoor.json`` (``--no-plot``: not).
``--jobs N`` walks N at once, one process each; every walk prints its progress each
``--progress-s`` simulated seconds. ``--calibration-rows FILE`` walks the simulated treadmill
instead (:data:`CALIBRATION_WALKS`) and writes the fused speed model's calibration rows.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from exo_daemon.assembly import build_daemon
from exo_daemon.control.observers import TickSample
from exo_daemon.control.table_file import load_profile_table
from exo_daemon.settings import ExoConfig, load_exo_config
from exo_daemon.simulation.backend import SimulatedMotors
from exo_daemon.simulation.outdoor_walk import Route, RouteWalker, named_route
from exo_daemon.simulation.simulated_exo import SimulatedExo
from exo_daemon.simulation.walk_record import ACTIVITY, DEMO_ROUTE, STRIDES, WalkRecorder, walk_view
from exo_daemon.simulation.walker import OutdoorRoute
from exo_protocol.config_loader import build, to_dict
from exo_protocol.seeds import seed_arg


def _rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


class Progress:
    """Prints, every ``every_s`` of simulated time, how far the walk has come (to ``out``)."""

    def __init__(self, label: str, walker: RouteWalker, length_m: float, every_s: float = 60.0, out: TextIO | None = None) -> None:
        self.label, self.walker, self.length_m, self.every_s = label, walker, length_m, every_s
        self.out = out or sys.stderr
        self.next_t = every_s
        self.wall0 = time.monotonic()

    def offer(self, s: TickSample) -> None:
        if s.t < self.next_t:
            return
        self.next_t += self.every_s
        w = self.walker
        print(
            f"  {self.label}: {w.distance:.0f} of {self.length_m:.0f} m, {s.t:.0f} s simulated, {time.monotonic() - self.wall0:.0f} s wall",
            file=self.out,
            flush=True,
        )


def walk_route(cfg: ExoConfig, name: str | Route, seed: int, progress_s: float = 0.0) -> tuple[dict[str, np.ndarray], RouteWalker, float]:
    """Walk route ``name`` (a name of :func:`named_route`, :data:`DEMO_ROUTE`, or a :class:`Route`)
    with ``seed`` (the simulation's seed too); the recorded columns, the walker, and the control
    period (s). ``progress_s`` > 0: print the progress every that many simulated seconds (stderr)."""
    d = to_dict(cfg)
    d["simulation"]["seed"] = seed
    cfg = build(ExoConfig, d)
    schedule = OutdoorRoute(cfg.simulation.route_m) if name == DEMO_ROUTE else named_route(name, seed) if isinstance(name, str) else name
    with build_daemon(cfg, load_profile_table(), SimulatedMotors(cfg, schedule)) as dm:
        sim = dm.motors.sim
        assert isinstance(sim, SimulatedExo)
        walker: Any = walk_view(sim.walker, cfg.simulation.route_m, seed)
        route = walker.route
        rec = WalkRecorder(walker, [dm.loop.legs[leg].limiter for leg in ("left", "right")])
        rec.request_stop = dm.loop.request_stop
        dm.loop.observers.append(rec)
        if progress_s > 0:
            dm.loop.observers.append(Progress(f"{route.name}/{seed}", walker, route.length_m, progress_s))
        dm.loop.supervisor.request_assist()
        dm.loop.run(route.length_m / 0.3 + 600.0)  # a bound: the recorder stops it at the route's end
        return rec.arrays(), walker, 1.0 / cfg.control.rate_hz


#: (speed m/s, grade) of the simulated treadmill walks that ``--calibration-rows`` records
CALIBRATION_WALKS = (
    *((v, 0.0) for v in (0.6, 0.8, 1.0, 1.2, 1.4, 1.6)),
    *((1.0, gr) for gr in (0.05, 0.09, -0.05, -0.09)),
)


def calibration_rows(
    cfg: ExoConfig, seed: int, seconds: float = 24.0, settle_s: float = 6.0, progress: bool = True
) -> list[tuple[float, ...]]:
    """The fused model's calibration rows (:mod:`exo_daemon.gait.fusion_calibration`) of the
    simulated wearer ``seed`` on a treadmill at :data:`CALIBRATION_WALKS`, ``seconds`` each,
    from ``settle_s`` after full assistance on (the wearer has reached the belt's speed; as
    ``exo daemon calibrate --record`` skips the first strides)."""
    from exo_daemon.gait.fusion_calibration import stride_rows
    from exo_daemon.simulation.outdoor_walk import treadmill_route

    rows: list[tuple[float, ...]] = []
    for v, grade in CALIBRATION_WALKS:
        if progress:
            print(f"treadmill {v:g} m/s, grade {grade:+g} ...", file=sys.stderr, flush=True)
        cols, _, _ = walk_route(cfg, treadmill_route(v, grade, seconds, seed), seed)
        keep = np.nonzero((cols["share"] >= 1.0) & (cols["t"] >= cols["t"][np.argmax(cols["share"] >= 1.0)] + settle_s))[0]
        if keep.size == 0:
            continue
        sl = slice(int(keep[0]), int(keep[-1]) + 1)
        t = cols["t"][sl]
        q = {"left": cols["q_l"][sl], "right": cols["q_r"][sl]}
        qd = {"left": cols["qd_l"][sl], "right": cols["qd_r"][sl]}
        rows += stride_rows(list(t), {k: list(x) for k, x in q.items()}, {k: list(x) for k, x in qd.items()}, cfg.gait, v, grade)
    return rows


def _stride_windows(walker: RouteWalker, after: int) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """(transition windows, irregular windows) in s: the ``after`` strides from each start,
    change of pace or slope's edge; each irregular stride (curb, stumble, turn) and the next."""
    starts = walker.stride_starts
    kinds = walker.stride_kinds
    slopes = walker.stride_slopes
    trans, irr = [], []
    for i in range(len(starts)):
        t0, v = starts[i]
        end = starts[min(i + after, len(starts) - 1)][0] if i + after < len(starts) else t0 + 5.0
        prev_v = starts[i - 1][1] if i else 0.0
        edge = i == 0 or kinds[i] == "first" or abs(v - prev_v) > 0.05 or (i and abs(slopes[i] - slopes[i - 1]) > 0.005)
        if edge:
            trans.append((t0, end))
        if kinds[i] in ("curb", "stumble", "turn"):
            nxt = starts[i + 2][0] if i + 2 < len(starts) else t0 + 3.0
            irr.append((t0, nxt))
    return trans, irr


def _mask(t: np.ndarray, windows: list[tuple[float, float]]) -> np.ndarray:
    m = np.zeros(t.shape, dtype=bool)
    for a, b in windows:
        m[np.searchsorted(t, a) : np.searchsorted(t, b)] = True
    return m


def figures(cols: dict[str, np.ndarray], walker: RouteWalker, dt: float, after: int, rate_nm_s: float) -> dict[str, Any]:
    """The figures of one walk (see the module's docstring)."""
    t = cols["t"]
    full = cols["share"] >= 1.0
    walk = cols["activity"] == ACTIVITY["walk"]
    trans, irr = _stride_windows(walker, after)
    m_trans, m_irr = _mask(t, trans), _mask(t, irr)
    stride = cols["stride"]
    regular = np.isin(stride, [STRIDES.index("normal"), STRIDES.index("turn")])
    steady = full & walk & regular & ~m_trans & ~m_irr
    err_true = np.concatenate([cols["tt_l"] - cols["td_l"], cols["tt_r"] - cols["td_r"]])
    err_est = np.concatenate([cols["th_l"] - cols["td_l"], cols["th_r"] - cols["td_r"]])
    both = np.concatenate

    flat = np.abs(cols["slope"]) < 0.005
    sp_err = cols["speed"] - cols["speed_true"]
    sp = full & walk
    out: dict[str, Any] = {
        "walked_m": walker.distance,
        "seconds": float(t[-1]),
        "track_true_steady_nm": _rms(err_true[both([steady, steady])]),
        "track_est_steady_nm": _rms(err_est[both([steady, steady])]),
        "track_true_assisted_nm": _rms(err_true[both([full & walk, full & walk])]),
        "track_est_assisted_nm": _rms(err_est[both([full & walk, full & walk])]),
        "speed_rmse_mps": _rms(sp_err[sp]),
        "speed_rmse_flat_mps": _rms(sp_err[sp & flat]),
        "speed_rmse_after_transitions_mps": _rms(sp_err[sp & m_trans & flat]),
        "speed_rmse_slopes_mps": _rms(sp_err[sp & ~flat]),
        "speed_bias_slopes_mps": float(np.nanmean(sp_err[sp & ~flat])) if np.any(sp & ~flat) else math.nan,
        "assisted_walking_share": float(np.mean(cols["share"][walk] > 0)) if np.any(walk) else math.nan,
    }
    # Not walking: time to zero after each stop, peak command standing / sitting after it.
    u = np.maximum(np.abs(cols["u_l"]), np.abs(cols["u_r"]))
    stops = []
    not_walking_after = np.zeros(t.shape, dtype=bool)
    log = walker.log
    walk_starts = [lt for lt, k in log if k == "walk"]
    for lt, k in log:
        if k != "stop":
            continue
        nxt = next((w for w in walk_starts if w > lt), t[-1])
        i0, i1 = np.searchsorted(t, lt), np.searchsorted(t, nxt)
        nz = np.nonzero(u[i0:i1] > 0.0)[0]
        t_zero = float(t[i0 + nz[-1]] + dt - lt) if nz.size else 0.0
        last_stride = [s for s in walker.stride_starts if s[0] < lt]
        stride_s = lt - last_stride[-1][0] if last_stride else math.nan
        stops.append({"at_s": lt, "to_zero_s": t_zero, "last_stride_s": stride_s, "peak_nm": float(u[i0:i1].max()) if i1 > i0 else 0.0})
        not_walking_after[np.searchsorted(t, lt + t_zero) : i1] = True
    standing = cols["activity"] != ACTIVITY["walk"]
    first_walk = walk_starts[0] if walk_starts else t[-1]
    out["stops"] = stops
    out["stop_to_zero_max_s"] = max((s["to_zero_s"] for s in stops), default=math.nan)
    out["stop_to_zero_over_stride_max"] = max((s["to_zero_s"] / s["last_stride_s"] for s in stops), default=math.nan)
    out["stop_peak_until_zero_nm"] = max((s["peak_nm"] for s in stops), default=math.nan)
    before_first = t < first_walk
    out["not_walking_peak_nm"] = float(u[(standing & not_walking_after) | before_first].max(initial=0.0))
    out["sitting_peak_nm"] = float(u[cols["activity"] == ACTIVITY["sit"]].max(initial=0.0))
    # Irregular strides: the largest command step and the desired torque's.
    du = np.maximum(np.abs(np.diff(cols["u_l"])), np.abs(np.diff(cols["u_r"])))
    dtd = np.maximum(np.abs(np.diff(cols["td_l"])), np.abs(np.diff(cols["td_r"])))
    mi, ms = m_irr[1:], steady[1:]
    out["irregular_strides"] = len(irr)
    out["irregular_max_step_nm"] = float(du[mi].max(initial=0.0))
    out["irregular_max_rate_nm_s"] = float(du[mi].max(initial=0.0) / dt)
    out["irregular_max_desired_step_nm"] = float(dtd[mi].max(initial=0.0))
    out["irregular_rate_limited_ticks"] = int(cols["rate_hit"][m_irr].sum())
    out["irregular_peak_nm"] = float(u[m_irr].max(initial=0.0))
    out["steady_max_step_nm"] = float(du[ms].max(initial=0.0))
    out["steady_max_desired_step_nm"] = float(dtd[ms].max(initial=0.0))
    out["rate_limited_ticks"] = int(cols["rate_hit"].sum())
    out["max_step_nm"] = float(du.max(initial=0.0))
    out["limiter_rise_per_tick_nm"] = rate_nm_s * dt
    # Resume: strides after each start until the share is whole / above zero.
    resumes = []
    strides_col = cols["strides"]
    for ws in walk_starts:
        i0 = np.searchsorted(t, ws)
        nxt = next((lt for lt, k in log if k == "stop" and lt > ws), t[-1])
        i1 = np.searchsorted(t, nxt)
        seg = cols["share"][i0:i1]
        n0 = strides_col[i0]
        first_any = np.nonzero(seg > 0)[0]
        first_full = np.nonzero(seg >= 1.0)[0]
        resumes.append(
            {
                "at_s": ws,
                "strides_to_any": float(strides_col[i0 + first_any[0]] - n0 + 1) if first_any.size else math.nan,
                "strides_to_full": float(strides_col[i0 + first_full[0]] - n0 + 1) if first_full.size else math.nan,
            }
        )
    out["resumes"] = resumes
    out["resume_strides_max"] = max((r["strides_to_full"] for r in resumes), default=math.nan)
    return out


def _apply_sets(cfg: ExoConfig, sets: list[str]) -> ExoConfig:
    if not sets:
        return cfg
    d = to_dict(cfg)
    for item in sets:
        key, _, value = item.partition("=")
        section, _, name = key.partition(".")
        if section not in d or name not in d[section]:
            raise SystemExit(f"--set {item}: no setting {key}")
        old = d[section][name]
        d[section][name] = (
            type(old)(float(value))
            if isinstance(old, (int, float)) and not isinstance(old, bool)
            else (value.lower() == "true" if isinstance(old, bool) else value)
        )
    return build(ExoConfig, d)


def _seeds(text: str) -> list[int]:
    """argparse type: comma-separated seeds, at least one."""
    seeds = [seed_arg(s.strip()) for s in text.split(",") if s.strip()]
    if not seeds:
        raise argparse.ArgumentTypeError(f"expected comma-separated seeds, got {text!r}")
    return seeds


def _routes(text: str) -> list[str]:
    """argparse type: comma-separated route names of :func:`named_route`, at least one."""
    from exo_daemon.simulation.outdoor_walk import ROUTES

    names = [r.strip() for r in text.split(",") if r.strip()]
    known = (*ROUTES, DEMO_ROUTE)
    bad = [n for n in names if n not in known]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown route(s) {', '.join(bad) or '(none given)'}: one of {', '.join(known)}")
    return names


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="exo bench outdoor", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--routes", type=_routes, default=["park", "town", "hill"], help="comma-separated route names")
    ap.add_argument("--seeds", type=_seeds, default=[101, 102], help="comma-separated seeds (each route is walked once per seed)")
    ap.add_argument("--after-strides", type=int, default=4, help="strides after a transition counted as its aftermath")
    ap.add_argument("--set", action="append", default=[], help="override a setting, e.g. gait.speed_estimator=cadence")
    ap.add_argument("--out", type=Path, default=Path("runs/bench"))
    ap.add_argument("--jobs", type=int, choices=range(1, 9), default=1, metavar="N", help="walks run at once, one process each (1-8)")
    ap.add_argument("--progress-s", type=float, default=60.0, help="print each walk's progress every this many simulated s (0: never)")
    ap.add_argument("--no-plot", action="store_true", help="no PNG of each walk beside the JSON")
    ap.add_argument(
        "--calibration-rows",
        type=Path,
        default=None,
        help="instead of routes: walk the simulated treadmill (speeds and grades) and write the fused model's calibration rows here",
    )
    args = ap.parse_args(argv)
    if not math.isfinite(args.progress_s) or args.progress_s < 0:
        ap.error(f"--progress-s must be a finite number >= 0, got {args.progress_s}")
    return args


def _walk_one(cfg: ExoConfig, name: str, seed: int, args: argparse.Namespace) -> tuple[str, dict[str, Any], str | None, float]:
    """Walk one route and seed: (its description, its figures, the PNG's path or None, wall s)."""
    wall0 = time.monotonic()
    cols, walker, dt = walk_route(cfg, name, seed, args.progress_s)
    f = figures(cols, walker, dt, args.after_strides, cfg.actuator.rate_limit_nm_s)
    png = None
    if not args.no_plot:
        from exo_pbbo.study.walk_plot import draw_walk

        title = f"{walker.route.describe()}; speed_estimator {cfg.gait.speed_estimator}"
        png = str(draw_walk(cols, title, args.out / f"bench_outdoor_{name}_{seed}.png"))
    return walker.route.describe(), f, png, time.monotonic() - wall0


def _walk_one_star(job: tuple[ExoConfig, str, int, argparse.Namespace]) -> tuple[str, dict[str, Any], str | None, float]:
    return _walk_one(*job)


def _fmt(x: float, nd: int = 3) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    cfg = _apply_sets(load_exo_config(), args.set)
    routes, seeds = args.routes, args.seeds
    if args.calibration_rows is not None:
        from exo_daemon.gait.fusion_calibration import HEADER

        rows = calibration_rows(cfg, seeds[0])
        args.calibration_rows.parent.mkdir(parents=True, exist_ok=True)
        with args.calibration_rows.open("w") as fh:
            fh.write(HEADER + "\n")
            fh.writelines(",".join(f"{x:.5f}" for x in r) + "\n" for r in rows)
        print(
            f"wrote {len(rows)} rows (wearer seed {seeds[0]}) to {args.calibration_rows};"
            f" fit them: exo daemon calibrate {args.calibration_rows} --fusion"
        )
        return 0
    g = cfg.gait
    print(
        f"settings: speed_estimator {g.speed_estimator}, walking_gate {g.walking_gate}, resume_strides {g.resume_strides},"
        f" stop_after_cycles {g.stop_after_cycles}, still_s {g.still_s}, stop_fade_s {g.stop_fade_s}, stop_bound_s {g.stop_bound_s},"
        f" phase_correction_cycles {g.phase_correction_cycles}, ndob_x {cfg.control.ndob_x}"
        + (f"; --set {' '.join(args.set)}" if args.set else "")
    )
    report: dict[str, Any] = {"settings": args.set, "routes": {}}
    args.out.mkdir(parents=True, exist_ok=True)
    jobs = [(cfg, name, seed, args) for name in routes for seed in seeds]
    print(
        f"{len(jobs)} walks ({', '.join(f'{n}/{s}' for _, n, s, _ in jobs)}), {min(args.jobs, len(jobs))} at once ...",
        file=sys.stderr,
        flush=True,
    )
    if args.jobs > 1 and len(jobs) > 1:
        import multiprocessing

        with multiprocessing.get_context("fork").Pool(min(args.jobs, len(jobs))) as pool:
            results = pool.map(_walk_one_star, jobs, chunksize=1)
    else:
        results = [_walk_one(*job) for job in jobs]
    for (_, name, seed, _), (described, f, png, wall) in zip(jobs, results):
        if f:
            report["routes"][f"{name}/{seed}"] = f
            f["wall_s"] = wall
            f["png"] = png
            print(
                f"\n{described}: {f['walked_m']:.0f} m in {f['seconds']:.0f} s (simulated; {wall:.0f} s wall)" + (f", {png}" if png else "")
            )
            print(
                f"  tracking while walking (Nm RMS): true-des steady {_fmt(f['track_true_steady_nm'])}, all assisted"
                f" {_fmt(f['track_true_assisted_nm'])}; est-des steady {_fmt(f['track_est_steady_nm'])}, all assisted"
                f" {_fmt(f['track_est_assisted_nm'])}"
            )
            print(
                f"  speed RMSE (m/s): all {_fmt(f['speed_rmse_mps'], 4)}, flat {_fmt(f['speed_rmse_flat_mps'], 4)},"
                f" flat after transitions {_fmt(f['speed_rmse_after_transitions_mps'], 4)}, slopes {_fmt(f['speed_rmse_slopes_mps'], 4)}"
                f" (bias {_fmt(f['speed_bias_slopes_mps'], 4)})"
            )
            st = f["stops"]
            print(
                f"  stops ({len(st)}): command zero after {', '.join(_fmt(s['to_zero_s'], 2) for s in st)} s"
                f" (last stride {', '.join(_fmt(s['last_stride_s'], 2) for s in st)} s); peak until zero"
                f" {_fmt(f['stop_peak_until_zero_nm'], 2)} Nm; peak standing/sitting after that {_fmt(f['not_walking_peak_nm'], 3)} Nm"
            )
            rs = f["resumes"]
            print(
                f"  starts ({len(rs)}): strides until assistance begins {', '.join(_fmt(r['strides_to_any'], 0) for r in rs)},"
                f" until whole {', '.join(_fmt(r['strides_to_full'], 0) for r in rs)}"
            )
            print(
                f"  irregular strides ({f['irregular_strides']}): largest command step {_fmt(f['irregular_max_step_nm'])} Nm"
                f" ({_fmt(f['irregular_max_rate_nm_s'], 0)} Nm/s; limiter rise {_fmt(f['limiter_rise_per_tick_nm'], 2)} Nm/tick),"
                f" desired-torque step {_fmt(f['irregular_max_desired_step_nm'])} Nm, peak {_fmt(f['irregular_peak_nm'], 2)} Nm,"
                f" rate-limited ticks {f['irregular_rate_limited_ticks']}; steady strides: step {_fmt(f['steady_max_step_nm'])} Nm,"
                f" desired {_fmt(f['steady_max_desired_step_nm'])} Nm; whole walk: step {_fmt(f['max_step_nm'])} Nm,"
                f" rate-limited ticks {f['rate_limited_ticks']}"
            )
    path = args.out / "bench_outdoor.json"
    path.write_text(json.dumps(report, indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

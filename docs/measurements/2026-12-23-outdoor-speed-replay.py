"""Speed estimators replayed offline on the simulated wearer's thighs, beside oracles.

The walking gate, the gait detectors and a speed estimator see only the hip angles and
velocities, so they can be replayed on the route walker's thighs without the motors, the
strap or the control law (the strap's deflection, < 0.01 rad, is left out): about 30 times
faster than ``exo bench outdoor``. The figures use the bench's masks (full assistance,
walking, flat ground; the 4 strides after a transition).

Oracles, from the walker's truth (the speed is drawn per stride and holds from one left heel
strike to the next):

* ``late``: the true speed of the last completed stride (what an estimator knows that
  learns each stride's speed exactly, but only once the stride is over);
* ``cadence_now``: the paper's model on the current stride's own cycle time from its first
  moment (no lag; what is left is the wearer's stride-to-stride cadence variability);
* ``quarter``: the paper's model on the current stride's cycle time from a quarter stride
  after its heel strike (the first moment a landmark of the new stride has been passed),
  the last stride's before that;
* ``quarter_robust``: ``quarter``, but in a curb's or a stumble's stride (whose cadence is not
  its speed) the last stride's true speed: the best the hip angles could be asked for.

Usage: python docs/measurements/2026-12-23-outdoor-speed-replay.py ROUTE SEED [key=value ...]
(keys of the gait section, as gait.speed_estimator=fused).
"""

from __future__ import annotations

import math
import sys

import numpy as np

from exo_bench.outdoor import ACTIVITY, STRIDES, _apply_sets, _mask, _rms, _stride_windows
from exo_daemon.gait.cycle_detector import GaitDetector, speed_from_cycle
from exo_daemon.gait.overrun import CycleOverrun, OverrunSpeed
from exo_daemon.gait.speed import StrideSpeed
from exo_daemon.gait.speed_fusion import FusedSpeed
from exo_daemon.gait.walking import WalkingGate
from exo_daemon.settings import load_exo_config
from exo_daemon.simulation.outdoor_walk import RouteWalker, named_route, treadmill_route

LEGS = ("left", "right")


def cadence_ct(gait, det):
    """The loop's cadence estimator's cycle time (s): both legs' detectors' means."""
    legs = [d for d in det.values() if d.cycle_time is not None]
    if not legs:
        return None
    cts = [d.cycle_time for d in legs]
    ct = sum(cts) / len(cts)
    if len(cts) == 2 and abs(cts[0] - cts[1]) > gait.change_threshold_pct / 100.0 * ct:
        ct = max(legs, key=lambda d: d.last_event or 0.0).cycle_time or ct
    return ct


def replay(cfg, route_name, seed, estimator_factory=None):
    gait, dt = cfg.gait, 1.0 / cfg.control.rate_hz
    if route_name.startswith("treadmill:"):  # treadmill:V[:grade], 60 s
        parts = route_name.split(":")
        route = treadmill_route(float(parts[1]), float(parts[2]) if len(parts) > 2 else 0.0, 60.0, seed)
    else:
        route = named_route(route_name, seed)
    w = RouteWalker(route, gait, cfg.simulation.stride_cv, seed)
    det = {leg: GaitDetector(gait, dt) for leg in LEGS}
    gate = WalkingGate(gait, dt)
    ss = StrideSpeed(gait)
    fused = FusedSpeed(gait) if gait.speed_estimator == "fused" else None
    over = CycleOverrun(gait.hysteresis_rad, gait.max_cycle_s) if gait.speed_overrun and fused is None else None
    base_ct = None
    over_speed = OverrunSpeed(gait, dt)
    custom = estimator_factory(gait, dt) if estimator_factory else None
    n = int((route.length_m / 0.3 + 600.0) / dt)
    cols = {k: [] for k in ("t", "speed", "speed_true", "share", "activity", "slope", "ct_true", "stride", "dv")}
    cur = None
    t = 0.0
    for _ in range(n):
        t += dt
        w.advance(dt)
        event = False
        for leg in LEGS:
            q, qd = w.thigh(leg)
            d = det[leg]
            before = d.last_event
            d.update(t, q)
            gate.angle(leg, q, qd)
            if d.last_event != before:
                event = True
                if gate.event(leg, t) and gate.cycle_time is not None:
                    ss.cycle(gate.cycle_time)
            if over is not None:
                over.update(leg, t, q, d.reference)
            if fused is not None:
                fused.angle(leg, t, q, qd, d.reference, gate.irregular(leg))
            if custom is not None:
                custom.angle(leg, t, q, qd, d.reference, gate.irregular(leg), d.last_event != before)
        if custom is not None:
            cur = custom.speed(t)
        elif fused is not None:
            cur = fused.speed(t)[0]
        else:
            if event or base_ct is None:
                base_ct = ss.speed()[1] if gait.speed_estimator == "stride" else cadence_ct(gait, det)
            ct = base_ct
            cur = None if ct is None else speed_from_cycle(ct, gait.speed_a, gait.speed_b, gait.speed_k)
            if over is not None and ct is not None and cur is not None:
                cur, _ = over_speed.speed(cur, ct, over.floor(t))
        share = gate.update(t)
        if gate.just_stopped:
            for d in det.values():
                d.forget()
            ss.forget()
            if fused is not None:
                fused.forget()
            if custom is not None:
                custom.forget()
            if over is not None:
                over.forget()
                over_speed.forget()
            cur = base_ct = None
        cols["t"].append(t)
        cols["speed"].append(cur if cur is not None else math.nan)
        cols["speed_true"].append(w.speed)
        cols["share"].append(share)
        cols["activity"].append(ACTIVITY[w.activity])
        cols["slope"].append(w.slope)
        cols["ct_true"].append(w.cycle_time if w.activity == "walk" else math.nan)
        cols["stride"].append(STRIDES.index(w.stride_kind))
        ss_ = w.stride_starts
        cols["dv"].append(ss_[-1][1] - ss_[-2][1] if len(ss_) >= 2 and w.activity == "walk" else 0.0)
        if w.finished_at is not None and t > w.finished_at + 3.0:
            break
    return {k: np.asarray(v, dtype=float) for k, v in cols.items()}, w


def _v(ct, g):
    return g.speed_a * np.exp(g.speed_k * ct) + g.speed_b


def oracles(cols, w, gait):
    """Oracle estimates (arrays over the ticks), see the module's docstring."""
    t = cols["t"]
    starts = np.array([s[0] for s in w.stride_starts])
    speeds = np.array([s[1] for s in w.stride_starts])
    idx = np.searchsorted(starts, t, side="right") - 1  # the stride each tick is in
    ok = idx >= 1
    late = np.full(t.shape, np.nan)
    late[ok] = speeds[idx[ok] - 1]
    ct = cols["ct_true"]
    now = _v(ct, gait)
    # quarter: this stride's cadence from 25 % of it on, the previous stride's before that
    quarter = now.copy()
    stride_t0 = np.where(idx >= 0, starts[np.maximum(idx, 0)], np.nan)
    early = (t - stride_t0) < 0.25 * ct
    prev_ct = np.full(t.shape, np.nan)
    prev_ct[1:] = ct[:-1]
    # the previous stride's cycle time: at each tick, ct of the tick just before this stride began
    start_ticks = np.searchsorted(t, starts)
    ct_before = np.full(len(starts), np.nan)
    ct_before[1:] = ct[np.maximum(start_ticks[1:] - 1, 0)]
    pq = ct_before[np.maximum(idx, 0)]
    quarter[early] = _v(pq[early], gait)
    kind = cols["stride"].astype(int)
    odd = np.isin(kind, [STRIDES.index("curb"), STRIDES.index("stumble")])
    best = np.where(odd, late, quarter)
    return {"late": late, "cadence_now": now, "quarter": quarter, "quarter_robust": best}


def speed_figures(cols, w, est, after=4):
    t = cols["t"]
    sp = (cols["share"] >= 1.0) & (cols["activity"] == ACTIVITY["walk"])
    flat = np.abs(cols["slope"]) < 0.005
    trans, _ = _stride_windows(w, after)
    mt = _mask(t, trans)
    e = est - cols["speed_true"]
    return {
        "flat": _rms(e[sp & flat]),
        "flat_steady": _rms(e[sp & flat & ~mt]),
        "flat_after": _rms(e[sp & flat & mt]),
        "flat_bias": float(np.nanmean(e[sp & flat])),
        "share_after": float(np.mean(mt[sp & flat])),
        "slopes_bias": float(np.nanmean(e[sp & ~flat])) if np.any(sp & ~flat) else math.nan,
    }


def budget(cols, est):
    """Each kind of stride's share of the flat-ground squared error (and its own RMSE)."""
    sp = (cols["share"] >= 1.0) & (cols["activity"] == ACTIVITY["walk"]) & (np.abs(cols["slope"]) < 0.005)
    e2 = (est - cols["speed_true"]) ** 2
    e2 = np.where(np.isfinite(e2), e2, 0.0)
    total = e2[sp].sum()
    kind = cols["stride"].astype(int)
    pace = (kind == STRIDES.index("normal")) & (np.abs(cols["dv"]) > 0.01)
    out = {}
    for name, m in (
        *((k, (kind == STRIDES.index(k)) & ~(pace if k == "normal" else np.zeros_like(pace))) for k in STRIDES[1:]),
        ("pace change", pace),
    ):
        mm = sp & m
        if mm.any():
            out[name] = (e2[mm].sum() / total, float(np.sqrt(e2[mm].mean())), float(mm.mean() if False else mm.sum() / sp.sum()))
    return out


def main(argv):
    route, seed = argv[0], int(argv[1])
    cfg = _apply_sets(load_exo_config(), [a if "." in a.split("=")[0] else "gait." + a for a in argv[2:]])
    cols, w = replay(cfg, route, seed)
    rows = {"estimator": cols["speed"], **oracles(cols, w, cfg.gait)}
    print(f"{route}/{seed} {cfg.gait.speed_estimator} {' '.join(argv[2:])}")
    for name, est in rows.items():
        f = speed_figures(cols, w, est)
        print(
            f"  {name:12s} flat {f['flat']:.4f}  steady {f['flat_steady']:.4f}  after transitions {f['flat_after']:.4f}"
            f"  bias {f['flat_bias']:+.4f}  (after-share {f['share_after']:.2f})  slopes bias {f['slopes_bias']:+.4f}"
        )
        print("      " + ", ".join(f"{k} {a * 100:.0f}% ({r:.3f}, {n * 100:.0f}% of time)" for k, (a, r, n) in budget(cols, est).items()))


if __name__ == "__main__":
    main(sys.argv[1:])

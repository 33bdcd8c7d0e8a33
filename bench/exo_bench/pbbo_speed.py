"""Speed-aware sessions on simulated wearers whose ideal changes smoothly with speed.

Each wearer walks the protocol's speeds in order (0.6, 1.0, 1.4 m/s), ``votes`` votes each.
*Speed-aware*: each speed starts from the prior of the speeds before it
(:mod:`exo_pbbo.speed_prior`). *From scratch*: the last speed run alone, as the paper does. The
figures: votes until the true VA of the recommendation first reaches ``target_va`` at
the last speed (a session that never reaches it counts ``votes + 1``), the true VA at
``votes`` votes, the early-stop rule (:mod:`exo_pbbo.early_stop`): where it stops and the VA
there against the VA at ``votes``, the vote -> next proposal time at the last speed, and the
noise factor the speed-aware model chose for the carried votes (:mod:`exo_pbbo.prior_weight`).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from exo_pbbo.early_stop import ConfidenceStop
from exo_pbbo.optimizer import PbBO
from exo_pbbo.settings import EarlyStopSettings, ProtocolSettings, SpeedPriorSettings, StoppingSettings, load_pbbo_config
from exo_pbbo.speed_prior import EarlierSession, speed_prior
from exo_pbbo.stopping import StoppingRule, beats_next, rule_for
from exo_pbbo.validation import true_validation_accuracy
from exo_pbbo.wearers import SET_SEED_OFFSET, WEARER_SETS, SimulatedWearer, SpeedTrend

SPEEDS = (0.6, 1.0, 1.4)
#: The speed-aware part's wearer seeds start this far above the wearers' tables' (each set from its ``SET_SEED_OFFSET``).
SEED_BLOCK = 50_000


def speed_wearer(index: int, set_name: str) -> tuple[SimulatedWearer, SpeedTrend]:
    """Wearer ``index`` of the set (kinds cycle) and its speed trend, seeded apart from the other benchmark's."""
    kinds = WEARER_SETS[set_name]
    seed = SET_SEED_OFFSET[set_name] + SEED_BLOCK + index
    base = SimulatedWearer.random(seed, kind=kinds[index % len(kinds)])
    trend = SpeedTrend.random(np.random.default_rng([seed, 11]))
    return base, trend


def run_speed(
    opt: PbBO,
    wearer: SimulatedWearer,
    bounds: np.ndarray,
    votes: int,
    stop: EarlyStopSettings | None,
    seen: dict[str, list[Any]] | None = None,
) -> tuple[list[float], int | None, list[float]]:
    """True VA after 0..votes votes (index t), the vote count where the stop rule fires, and
    each vote's vote -> next proposal time (s). ``seen``: gets the recommendation (``recs``) and
    the probability that it beats the next candidate (``p_beats``) after each vote."""  # fmt: skip
    rule = None if stop is None else ConfidenceStop(bounds, stop.min_votes, stop.expected_va, stop.patience, seed=opt.seed)
    curve = [true_validation_accuracy(wearer.utility, opt.best(), bounds)]
    stopped = None
    latency = []
    a, b = opt.propose()
    for _ in range(votes):
        pref = wearer.vote(a, b)
        t0 = time.perf_counter()
        opt.observe(a, b, pref)
        a, b = opt.propose()
        latency.append(time.perf_counter() - t0)
        best = opt.best()
        curve.append(true_validation_accuracy(wearer.utility, best, bounds))
        if seen is not None:  # what the stopping rule sees after this vote
            seen["recs"].append([float(x) for x in best])
            seen["p_beats"].append(beats_next(opt, best, (a, b)))
        if rule is not None and stopped is None and rule.update(opt):
            stopped = opt.t
    return curve, stopped, latency


def run_until_stop(opt: PbBO, wearer: SimulatedWearer, bounds: np.ndarray, rule: StoppingRule) -> tuple[list[float], int, str]:
    """A session that ends when ``rule`` says so: true VA after 0..n votes, n, and the rule's reason."""
    curve = [true_validation_accuracy(wearer.utility, opt.best(), bounds)]
    a, b = opt.propose()
    while True:
        opt.observe(a, b, wearer.vote(a, b))
        state = rule.update(opt)
        curve.append(true_validation_accuracy(wearer.utility, opt.best(), bounds))
        if state.stop:
            return curve, opt.t, state.reason
        a, b = opt.propose()


def votes_to(curve: list[float], target: float) -> int:
    """First t with ``curve[t] >= target``; ``len(curve)`` (= votes + 1) if never."""
    for t, va in enumerate(curve):
        if va >= target:
            return t
    return len(curve)


def one_wearer(
    index: int,
    set_name: str,
    seed: int,
    bounds: np.ndarray,
    votes: int,
    prior_settings: SpeedPriorSettings,
    stop: EarlyStopSettings,
    pbbo: dict[str, Any] | None = None,
    stopping: StoppingSettings | None = None,
) -> dict[str, Any]:
    """Both arms on one wearer: the speed-aware chain over :data:`SPEEDS` and the last speed from
    scratch, ``votes`` votes each; with ``stopping``, also the speed-aware chain whose sessions end
    by that rule (each next speed's prior from the votes the rule let happen)."""
    pbbo = pbbo or {}
    base, trend = speed_wearer(index, set_name)
    sessions: list[EarlierSession] = []
    aware: list[dict[str, Any]] = []
    for k, v in enumerate(SPEEDS):
        wearer = base.at_speed(trend, v, seed=base.seed * 10 + k)
        prior = speed_prior(sessions, v, bounds, prior_settings)
        opt = PbBO(bounds, seed=seed * 10 + k, prior=prior, **pbbo)
        seen: dict[str, list[Any]] = {"recs": [], "p_beats": []}
        curve, stopped, latency = run_speed(opt, wearer, bounds, votes, stop, seen)
        aware.append({"speed": v, "curve": curve, "stopped": stopped, "latency_s": latency, "prior_factor": opt.prior_factor} | seen)
        sessions.append(EarlierSession(v, list(opt.history), opt.best()))
    last = SPEEDS[-1]
    wearer = base.at_speed(trend, last, seed=base.seed * 10 + len(SPEEDS) - 1)
    scratch = PbBO(bounds, seed=seed * 10 + len(SPEEDS) - 1, **pbbo)
    scratch_curve, scratch_stop, scratch_latency = run_speed(scratch, wearer, bounds, votes, stop)
    out = {"kind": base.kind, "aware": aware, "scratch": {"curve": scratch_curve, "stopped": scratch_stop, "latency_s": scratch_latency}}
    if stopping is not None:
        sessions = []
        chain = []
        for k, v in enumerate(SPEEDS):
            wearer = base.at_speed(trend, v, seed=base.seed * 10 + k)
            prior = speed_prior(sessions, v, bounds, prior_settings)
            opt = PbBO(bounds, seed=seed * 10 + k, prior=prior, **pbbo)
            curve, used, reason = run_until_stop(opt, wearer, bounds, rule_for(stopping, votes))
            chain.append({"speed": v, "curve": curve, "votes": used, "reason": reason})
            sessions.append(EarlierSession(v, list(opt.history), opt.best()))
        out["stopped"] = chain
    return out


def summarize(results: list[dict[str, Any]], target: float, votes: int) -> dict[str, Any]:
    """The figures of :func:`one_wearer` results at the last speed (and the stop rule at every speed)."""
    aware3 = [r["aware"][-1] for r in results]
    scratch = [r["scratch"] for r in results]
    n_aware = [votes_to(a["curve"], target) for a in aware3]
    n_scratch = [votes_to(s["curve"], target) for s in scratch]
    out: dict[str, Any] = {
        "sessions": len(results),
        "votes_to_target": {
            "speed_aware_mean": float(np.mean(n_aware)),
            "from_scratch_mean": float(np.mean(n_scratch)),
            "speed_aware_median": float(np.median(n_aware)),
            "from_scratch_median": float(np.median(n_scratch)),
            "reduction": 1.0 - float(np.mean(n_aware)) / max(float(np.mean(n_scratch)), 1e-9),
            "never_reached": {"speed_aware": int(sum(n > votes for n in n_aware)), "from_scratch": int(sum(n > votes for n in n_scratch))},
        },
        "final_va": {
            "speed_aware_mean": float(np.mean([a["curve"][-1] for a in aware3])),
            "from_scratch_mean": float(np.mean([s["curve"][-1] for s in scratch])),
            "speed_aware_worst": float(np.min([a["curve"][-1] for a in aware3])),
            "from_scratch_worst": float(np.min([s["curve"][-1] for s in scratch])),
        },
        "latency_ms_median_last_vote": {
            "speed_aware": 1000 * float(np.median([a["latency_s"][-1] for a in aware3])),
            "from_scratch": 1000 * float(np.median([s["latency_s"][-1] for s in scratch])),
        },
        "prior_factor_at_end": {
            ("no carried votes" if f is None else f"{f:g}"): sum(1 for a in aware3 if a["prior_factor"] == f)
            for f in sorted({a["prior_factor"] for a in aware3}, key=lambda f: -1.0 if f is None else f)
        },
        "start_va": {
            "speed_aware_mean": float(np.mean([a["curve"][0] for a in aware3])),
            "from_scratch_mean": float(np.mean([s["curve"][0] for s in scratch])),
        },
    }
    kinds = sorted({r["kind"] for r in results})
    out["by_kind"] = {
        k: {
            "votes_speed_aware": float(np.mean([n for n, r in zip(n_aware, results) if r["kind"] == k])),
            "votes_from_scratch": float(np.mean([n for n, r in zip(n_scratch, results) if r["kind"] == k])),
            "final_speed_aware": float(np.mean([r["aware"][-1]["curve"][-1] for r in results if r["kind"] == k])),
            "final_from_scratch": float(np.mean([r["scratch"]["curve"][-1] for r in results if r["kind"] == k])),
        }
        for k in kinds
    }
    stops = []
    for r in results:
        for k, a in enumerate(r["aware"]):
            used = a["stopped"] if a["stopped"] is not None else votes
            stops.append((k, used, a["curve"][used], a["curve"][-1]))
    out["early_stop"] = {
        f"speed_{k + 1}": {
            "votes_mean": float(np.mean([s[1] for s in stops if s[0] == k])),
            "va_at_stop_mean": float(np.mean([s[2] for s in stops if s[0] == k])),
            "va_at_full_mean": float(np.mean([s[3] for s in stops if s[0] == k])),
            "va_at_stop_worst": float(np.min([s[2] for s in stops if s[0] == k])),
        }
        for k in range(len(SPEEDS))
    }
    return out


def _job(job: tuple[int, str, int, StoppingSettings | None]) -> dict[str, Any]:
    index, set_name, votes, stopping = job
    from exo_protocol.safe_bounds import SafeBounds

    return one_wearer(index, set_name, index, SafeBounds().array(), votes, SpeedPriorSettings(), EarlyStopSettings(), stopping=stopping)


def run_speed_set(
    set_name: str, n_wearers: int, votes: int, jobs: int, bounds: np.ndarray, first: int = 0, stopping: StoppingSettings | None = None
) -> list[dict[str, Any]]:
    """:func:`one_wearer` for wearers ``first .. first + n_wearers - 1`` of ``set_name`` with the default
    settings (``jobs`` processes); ``stopping``: also the chain that stops by this rule."""
    work = [(first + i, set_name, votes, stopping) for i in range(n_wearers)]
    if jobs > 1:
        import multiprocessing

        with multiprocessing.get_context("fork").Pool(jobs) as pool:
            return list(pool.imap(_job, work, chunksize=1))
    return [_job(w) for w in work]


def print_speed(set_name: str, results: list[dict[str, Any]], votes: int, target: float = 0.95, first: int = 0) -> dict[str, Any]:
    """Print and return :func:`summarize` of ``results``."""
    s = summarize(results, target, votes)
    v, f, st = s["votes_to_target"], s["final_va"], s["start_va"]
    speeds = " -> ".join(f"{x:g}" for x in SPEEDS)
    drawn = f" from {first}" if first else ""
    print(f"\nspeed-aware sessions, {set_name} wearers ({s['sessions']} wearers{drawn}, speeds {speeds} m/s, {votes} votes each)")
    print(
        f"votes until true VA >= {target:g} at {SPEEDS[-1]:g} m/s: speed-aware mean {v['speed_aware_mean']:.2f} (median"
        f" {v['speed_aware_median']:.0f}), from scratch {v['from_scratch_mean']:.2f} (median {v['from_scratch_median']:.0f}):"
        f" {100 * v['reduction']:.0f} % fewer; never reached in {votes} votes: {v['never_reached']['speed_aware']} vs"
        f" {v['never_reached']['from_scratch']} (counted as {votes + 1})"
    )
    print(
        f"true VA at {SPEEDS[-1]:g} m/s before any vote: speed-aware {st['speed_aware_mean']:.3f},"
        f" from scratch {st['from_scratch_mean']:.3f}; after {votes}: {f['speed_aware_mean']:.3f}"
        f" (worst {f['speed_aware_worst']:.3f}) vs {f['from_scratch_mean']:.3f} (worst {f['from_scratch_worst']:.3f})"
    )
    print(
        "by kind (votes to target speed-aware / from scratch; final VA speed-aware / from scratch): "
        + "; ".join(
            f"{k} {x['votes_speed_aware']:.1f}/{x['votes_from_scratch']:.1f}, {x['final_speed_aware']:.3f}/{x['final_from_scratch']:.3f}"
            for k, x in s["by_kind"].items()
        )
    )
    lat = s["latency_ms_median_last_vote"]
    factors = ", ".join(f"{f}: {n}" for f, n in s["prior_factor_at_end"].items())
    print(
        f"vote -> next proposal at vote {votes}, {SPEEDS[-1]:g} m/s (median): speed-aware {lat['speed_aware']:.1f} ms,"
        f" from scratch {lat['from_scratch']:.1f} ms; carried votes' noise factor at the end (0: left out): {factors}"
    )
    es = EarlyStopSettings()
    rows = "; ".join(
        f"speed {k[-1]}: {x['votes_mean']:.1f} votes, VA {x['va_at_stop_mean']:.3f} (worst {x['va_at_stop_worst']:.3f})"
        f" vs {x['va_at_full_mean']:.3f} at {votes}"
        for k, x in s["early_stop"].items()
    )
    print(f"early stop (expected VA >= {es.expected_va:g} on {es.patience} votes in a row, at least {es.min_votes} votes): {rows}")
    return s


def print_stopped(set_name: str, results: list[dict[str, Any]], protocol: ProtocolSettings) -> dict[str, Any]:
    """Print and return the speed-aware chain that stops by the rule, against the same wearers'
    speed-aware chain of ``protocol.votes`` votes: votes used per speed (median, p90), true VA at
    the stop (mean, worst decile, worst), the loss (paired by wearer, with its standard error), and
    walking minutes per wearer-day against the paper's day (every speed from scratch, ``votes`` votes)."""
    from exo_bench.pbbo_stopping import clustered_paired, tail, walking_minutes

    out: dict[str, Any] = {}
    for k, v in enumerate(SPEEDS):
        used = [r["stopped"][k]["votes"] for r in results]
        at_stop = [r["stopped"][k]["curve"][-1] for r in results]
        full = [r["aware"][k]["curve"][-1] for r in results]
        loss, se = clustered_paired([f - a for f, a in zip(full, at_stop)], list(range(len(results))))
        out[f"{v:g}"] = {"votes_median": float(np.median(used)), "votes_p90": float(np.percentile(used, 90)),
                         "votes_mean": float(np.mean(used)), "true_va": tail(at_stop), "true_va_fixed": tail(full),
                         "loss": {"mean": loss, "se": se}}  # fmt: skip
    day_rule = [sum(walking_minutes(r["stopped"][k]["votes"], protocol, v) for k, v in enumerate(SPEEDS)) for r in results]
    day_fixed = sum(walking_minutes(protocol.votes, protocol, v) for v in SPEEDS)
    out["wearer_day_min"] = {"fixed_from_scratch": day_fixed, "rule_speed_aware_mean": float(np.mean(day_rule)),
                             "rule_speed_aware_median": float(np.median(day_rule)),
                             "rule_speed_aware_max": float(np.max(day_rule))}  # fmt: skip
    print(
        f"speed-aware sessions that stop by the rule, {set_name} wearers ({len(results)} wearers),"
        f" against the same chain at {protocol.votes} votes:"
    )
    for sp, x in out.items():
        if sp == "wearer_day_min":
            continue
        va, f, ls = x["true_va"], x["true_va_fixed"], x["loss"]
        se_text = "n/a" if ls["se"] is None else f"{ls['se']:.4f}"
        print(
            f"  {sp} m/s: votes median {x['votes_median']:.0f}, p90 {x['votes_p90']:.0f}, mean {x['votes_mean']:.1f}; true VA mean"
            f" {va['mean']:.3f}, worst decile {va['worst_decile']:.3f}, worst {va['worst']:.3f} (at {protocol.votes}: {f['mean']:.3f},"
            f" {f['worst_decile']:.3f}, {f['worst']:.3f}); loss {ls['mean']:+.4f} +/- {se_text}"
        )
    d = out["wearer_day_min"]
    print(
        f"  walking per wearer-day ({', '.join(f'{x:g}' for x in SPEEDS)} m/s, {protocol.strides_per_trial} strides a trial,"
        f" {protocol.validation_pairs} validation pairs a session): {d['fixed_from_scratch']:.1f} min at {protocol.votes} votes from"
        f" scratch (the paper); speed-aware with the rule mean {d['rule_speed_aware_mean']:.1f}, median"
        f" {d['rule_speed_aware_median']:.1f}, most {d['rule_speed_aware_max']:.1f} min"
    )
    return out


def shipped_protocol(votes: int, stopping: StoppingSettings) -> ProtocolSettings:
    """The shipped protocol with ``votes`` and ``stopping`` in place of its own."""
    from dataclasses import replace

    return replace(load_pbbo_config().protocol, votes=votes, stopping=stopping)

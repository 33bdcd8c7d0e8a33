"""The stopping rule's figures for ``exo bench pbbo``: votes used, final true VA, loss against 20 votes, walking time.

The rule (:mod:`exo_pbbo.stopping`) only ends a session, it never changes a proposal, so on a
session run for ``votes`` votes the rule's stop is found afterwards from what it would have
seen after each vote (the recommendation and the probability that it beats the next
candidate, recorded by :func:`exo_bench.pbbo.run_session`), and its true VA is the session's
VA at that vote: the loss against always ``votes`` votes is paired over the same sessions.

Walking time counts the trials only: each comparison walks ``strides_per_trial`` strides on A
and as many on B, at the cycle time the speed model ``v = A exp(K T) + B`` (``exo.yaml``'s
``gait``) gives at the speed; the settling stride after a switch and the time between trials
are not counted. A session is its optimization votes plus its ``validation_pairs``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from exo_daemon.gait.cycle_detector import cycle_from_speed
from exo_daemon.settings import load_exo_config
from exo_pbbo.settings import ProtocolSettings, StoppingSettings
from exo_pbbo.stopping import first_stop


def cycle_time_s(speed_mps: float) -> float:
    """Gait cycle time (s) at ``speed_mps`` from the shipped speed model (``exo.yaml`` ``gait``)."""
    g = load_exo_config().gait
    return cycle_from_speed(speed_mps, g.speed_a, g.speed_b, g.speed_k)


def walking_minutes(votes: float, protocol: ProtocolSettings, speed_mps: float) -> float:
    """Minutes walked in a session of ``votes`` optimization votes and the protocol's validation pairs."""
    comparisons = votes + protocol.validation_pairs
    return comparisons * 2 * protocol.strides_per_trial * cycle_time_s(speed_mps) / 60.0


def clustered_paired(diffs: Sequence[float], wearers: Sequence[Any]) -> tuple[float, float | None]:
    """Mean of paired differences and its standard error clustered by wearer (None for one wearer);
    the formula of :func:`exo_bench.pbbo.paired_difference`."""
    d = np.asarray(diffs, dtype=float)
    who = np.asarray(wearers)
    groups = np.unique(who)
    g, n = len(groups), len(d)
    residual = d - d.mean()
    sums = np.array([residual[who == w].sum() for w in groups])
    se = float(np.sqrt(g / (g - 1) * np.sum(sums**2)) / n) if g > 1 else None
    return float(d.mean()), se


def tail(values: Sequence[float]) -> dict[str, float]:
    """Mean, worst decile (mean of the lowest 10 %, at least one) and worst of ``values``."""
    v = np.sort(np.asarray(values, dtype=float))
    k = max(1, len(v) // 10)
    return {"mean": float(v.mean()), "worst_decile": float(v[:k].mean()), "worst": float(v[0])}


def stop_figures(sessions: list[dict[str, Any]], s: StoppingSettings, max_votes: int) -> dict[str, Any]:
    """The rule ``s`` on sessions with ``va_curve``, ``recs``, ``p_beats``, ``wearer``: votes used
    (median, p90, mean), true VA at the stop (mean, worst decile, worst), and the paired loss
    ``VA at max_votes - VA at the stop`` (mean and standard error clustered by wearer)."""
    used = [first_stop(r["recs"], r["p_beats"], s, max_votes) for r in sessions]
    at_stop = [r["va_curve"][n - 1] for r, n in zip(sessions, used)]
    full = [r["va_curve"][min(max_votes, len(r["va_curve"])) - 1] for r in sessions]
    loss, se = clustered_paired([f - a for f, a in zip(full, at_stop)], [r["wearer"] for r in sessions])
    return {
        "sessions": len(sessions),
        "votes": {"median": float(np.median(used)), "p90": float(np.percentile(used, 90)), "mean": float(np.mean(used))},
        "true_va": tail(at_stop),
        "true_va_fixed": tail(full),
        "loss": {"mean": loss, "se": se},
        "used": used,
    }


def by_kind_paired(results: dict[str, list[dict[str, Any]]], a: str, b: str, at_votes: int) -> dict[str, dict[str, Any]]:
    """True VA after ``at_votes`` votes of method ``a`` minus method ``b``, per wearer kind, paired
    over the sessions both ran: mean, standard error clustered by wearer, and each side's mean and worst."""
    theirs = {(r["wearer"], r["seed"]): r["va_curve"][at_votes - 1] for r in results[b]}
    out: dict[str, dict[str, Any]] = {}
    for kind in sorted({r["kind"] for r in results[a]}):
        rows = [(r["wearer"], r["va_curve"][at_votes - 1], theirs[k]) for r in results[a] if r["kind"] == kind
                and (k := (r["wearer"], r["seed"])) in theirs]  # fmt: skip
        mean, se = clustered_paired([x - y for _, x, y in rows], [w for w, _, _ in rows])
        out[kind] = {"sessions": len(rows), "mean": mean, "se": se,
                     "a_mean": float(np.mean([x for _, x, _ in rows])), "b_mean": float(np.mean([y for _, _, y in rows])),
                     "a_worst": float(np.min([x for _, x, _ in rows])), "b_worst": float(np.min([y for _, _, y in rows]))}  # fmt: skip
    return out


def _se(se: float | None) -> str:
    return "n/a" if se is None else f"{se:.4f}"


def print_stopping(set_name: str, sessions: list[dict[str, Any]], s: StoppingSettings, protocol: ProtocolSettings) -> dict[str, Any]:
    """Print and return :func:`stop_figures` of PbBO's sessions of a set, with walking minutes per
    session at 1.0 m/s and per wearer-day (the protocol's speeds, each session from scratch)."""
    f = stop_figures(sessions, s, protocol.votes)
    v, va, fixed, loss = f["votes"], f["true_va"], f["true_va_fixed"], f["loss"]
    rule = f"settled (JND {s.jnd_nm:g} Nm for {s.settled_votes} votes, P(beats next) >= {s.p_beats:g}, at least {s.min_votes} votes)"
    if s.rule == "fixed":
        rule = "fixed"
    print(f"stopping rule on PbBO's sessions of the {set_name} wearers: {rule}, at most {protocol.votes} votes")
    print(
        f"  votes used: median {v['median']:.0f}, p90 {v['p90']:.0f}, mean {v['mean']:.1f}; true VA at the stop: mean {va['mean']:.3f},"
        f" worst decile {va['worst_decile']:.3f}, worst {va['worst']:.3f} (at {protocol.votes}: {fixed['mean']:.3f},"
        f" {fixed['worst_decile']:.3f}, {fixed['worst']:.3f}); loss against {protocol.votes} votes {loss['mean']:+.4f}"
        f" +/- {_se(loss['se'])} (paired, standard error clustered by wearer)"
    )
    before_s = walking_minutes(protocol.votes, protocol, 1.0)
    after_s = walking_minutes(float(np.mean(f["used"])), protocol, 1.0)
    day_before = sum(walking_minutes(protocol.votes, protocol, x) for x in protocol.speeds_mps)
    day_after = sum(walking_minutes(float(np.mean(f["used"])), protocol, x) for x in protocol.speeds_mps)
    print(
        f"  walking ({protocol.strides_per_trial} strides a trial, {protocol.validation_pairs} validation pairs): a session at 1.0 m/s"
        f" {before_s:.1f} min at {protocol.votes} votes, {after_s:.1f} min with the rule (mean votes); a wearer-day"
        f" ({', '.join(f'{x:g}' for x in protocol.speeds_mps)} m/s, each from scratch) {day_before:.1f} -> {day_after:.1f} min"
    )
    f["walking_min"] = {"session_1mps_fixed": before_s, "session_1mps_rule": after_s, "day_fixed": day_before, "day_rule": day_after}
    return f


def print_at_votes(set_name: str, results: dict[str, list[dict[str, Any]]], at_votes: int) -> dict[str, Any]:
    """Print and return PbBO and No-W at ``at_votes`` votes: overall and per kind, paired."""
    pb = tail([r["va_curve"][at_votes - 1] for r in results["PbBO"]])
    nw = tail([r["va_curve"][at_votes - 1] for r in results["No-W (GP-UCB)"]])
    kinds = by_kind_paired(results, "PbBO", "No-W (GP-UCB)", at_votes)
    print(
        f"at {at_votes} votes, {set_name} wearers: PbBO true VA mean {pb['mean']:.3f} (worst decile {pb['worst_decile']:.3f}, worst"
        f" {pb['worst']:.3f}); No-W {nw['mean']:.3f} ({nw['worst_decile']:.3f}, {nw['worst']:.3f})"
    )
    print(
        "  PbBO minus No-W by kind (paired +/- standard error clustered by wearer; PbBO / No-W worst): "
        + "; ".join(f"{k} {x['mean']:+.4f} +/- {_se(x['se'])} ({x['a_worst']:.3f} / {x['b_worst']:.3f})" for k, x in kinds.items())
    )
    return {"PbBO": pb, "No-W (GP-UCB)": nw, "by_kind": kinds}

"""Sample-efficiency benchmark: PbBO vs its ablations and baselines on simulated wearers.

Run ``exo bench pbbo`` (or ``python -m exo_bench.pbbo``). Two sets of simulated wearers, split
by kind (:data:`exo_pbbo.wearers.TUNING_KINDS` / :data:`exo_pbbo.wearers.HELD_OUT_KINDS`): the
defaults were tuned on the first only, so the held-out table is the result. For each set
and method: true VA at ``--votes`` votes (mean, median, worst decile = mean of the worst
10 % of sessions, worst session), the paper-style VA from noisy validation votes, regret,
and the vote -> next proposal time of the last vote; PbBO's paired difference from each
other method on the same sessions, with its standard error clustered by wearer. Then the
recommendation rules on the same PbBO sessions (Algorithm 2's last x vs posterior mean vs
lcb), the latency at t = ``--votes`` with 2,000 and 20,000 candidates, and (``--part
speed``) the speed-aware sessions of :mod:`exo_bench.pbbo_speed`. Writes ``bench_pbbo.json`` and ``bench_pbbo.png``
into ``--out``. Every figure is measured in the run that prints it; latencies are
wall-clock on the machine that runs it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import tracemalloc
from collections.abc import Callable
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from exo_bench.pbbo_speed import SEED_BLOCK, print_speed, print_stopped, run_speed_set, shipped_protocol
from exo_bench.pbbo_stopping import print_at_votes, print_stopping
from exo_pbbo.optimizer import PAPER_SETTINGS, PbBO, RandomSearch
from exo_pbbo.sampling import uniform
from exo_pbbo.settings import OptimizerSettings, StoppingSettings, load_pbbo_config
from exo_pbbo.stopping import beats_next, expected_va_joint, wins_near
from exo_pbbo.validation import true_validation_accuracy, validation_accuracy, validation_pairs
from exo_pbbo.wearers import WEARER_SETS, SimulatedWearer, wearer_set
from exo_protocol.config_loader import ConfigError, build, to_dict
from exo_protocol.safe_bounds import SafeBounds

Factory = Callable[[np.ndarray, int], Any]


def method_factories(include_botorch: bool, quiet: bool = False, pbbo: dict[str, Any] | None = None) -> dict[str, Factory]:
    """The benchmark's methods by name; BoTorch's only if asked for and installed. ``pbbo``:
    settings of the "PbBO" row that differ from the defaults (``--pbbo KEY=VALUE``)."""
    over = dict(pbbo or {})
    methods: dict[str, Factory] = {
        "PbBO": lambda b, s: PbBO(b, seed=s, **over),
        "PbBO (paper exact)": lambda b, s: PbBO.paper(b, seed=s),
        "No-W (GP-UCB)": lambda b, s: PbBO(b, seed=s, adaptive_sampling=False),
        "Random search": lambda b, s: RandomSearch(b, seed=s),
    }
    if include_botorch:
        try:
            from exo_bench.botorch_baseline import BoTorchEUBO
        except ImportError as err:  # the optional `bench` extra is not installed
            if not quiet:
                print(f"(BoTorch row skipped: {err})", file=sys.stderr)
        else:
            methods["BoTorch PairwiseGP+EUBO"] = lambda b, s: BoTorchEUBO(b, seed=s)
    return methods


def parse_overrides(items: list[str], error: Callable[[str], Any]) -> dict[str, Any]:
    """``KEY=VALUE`` strings (VALUE in JSON, else a string) as PbBO settings, each checked by
    PbBO's own rules; ``error(message)`` for the first that is not one."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            error(f"--pbbo wants KEY=VALUE, got {item!r}")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        out[key.strip()] = value
    known = {f.name for f in fields(OptimizerSettings)}
    for key in out:
        if key not in known:
            error(f"--pbbo: {key!r} is not a PbBO setting (known: {', '.join(sorted(known))})")
    try:
        PbBO(SafeBounds().array(), **out)
    except (ValueError, TypeError) as err:
        error(f"--pbbo: {err}")
    return out


def parse_stopping(items: list[str], error: Callable[[str], Any]) -> StoppingSettings:
    """``KEY=VALUE`` strings over the shipped ``protocol.stopping``, checked by the config's own
    rules; ``error(message)`` naming the key for the first that is not one."""
    d = to_dict(load_pbbo_config().protocol.stopping)
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            error(f"--stopping wants KEY=VALUE, got {item!r}")
        try:
            d[key.strip()] = json.loads(text)
        except json.JSONDecodeError:
            d[key.strip()] = text
    try:
        return build(StoppingSettings, d, "protocol.stopping")
    except ConfigError as err:
        error(f"--stopping: {err}")
    raise AssertionError("unreachable")


def _progress(done: int, total: int, label: str) -> None:
    width = 30
    filled = int(width * done / max(total, 1))
    print(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} {label:<28}", end="", file=sys.stderr, flush=True)
    if done == total:
        print(file=sys.stderr)


RULES = {
    "robust": {"recommend": "robust"},
    "mean": {"recommend": "mean"},
    "lcb": {"recommend": "lcb"},
    "last (Algorithm 2)": {"recommend": "last"},
}


def run_session(opt: Any, wearer: SimulatedWearer, bounds: np.ndarray, votes: int, n_val: int, seed: int) -> dict[str, Any]:
    """One simulated session: ``votes`` A/B votes, then ``n_val`` blind validation votes.

    For a PbBO, also the true VA that each recommendation rule of :data:`RULES` would give
    after the same votes.
    """
    va_curve, lat, recs, p_beats, eva, wins = [], [], [], [], [], []
    probes = uniform(bounds, 300, np.random.default_rng([seed, 2718]))
    a, b = opt.propose()
    for _ in range(votes):
        pref = wearer.vote(a, b)
        t0 = time.perf_counter()
        opt.observe(a, b, pref)
        a, b = opt.propose()
        lat.append(time.perf_counter() - t0)
        rec = opt.best()
        va_curve.append(true_validation_accuracy(wearer.utility, rec, bounds))
        if isinstance(opt, PbBO):  # what the stopping rule sees after this vote
            recs.append([float(v) for v in rec])
            p_beats.append(beats_next(opt, rec, (a, b)))
            eva.append(expected_va_joint(opt, rec, probes))
            wins.append(wins_near(opt.history, rec, 0.6))
    best = opt.best()
    pairs = validation_pairs(best, bounds, n_val, np.random.default_rng([seed, 99]))
    va_paper = validation_accuracy(pairs, [wearer.vote(p.a, p.b) for p in pairs]) if n_val else float("nan")
    u_best = float(wearer.utility(best[None])[0])
    u_rand = float(wearer.utility(uniform(bounds, 2000, np.random.default_rng(12345))).mean())
    u_star = wearer.best_utility
    regret = (u_star - u_best) / max(u_star - u_rand, 1e-9)
    rules = {}
    if isinstance(opt, PbBO):
        kept = dict(opt.settings)
        for name, change in RULES.items():
            opt.settings.update(change)
            rules[name] = true_validation_accuracy(wearer.utility, opt.best(), bounds)
        opt.settings = kept
    out = {"kind": wearer.kind, "true_va": va_curve[-1], "va_curve": va_curve, "paper_va": va_paper, "regret": regret, "latency_s": lat,
           "recs": recs, "p_beats": p_beats, "eva": eva, "wins": wins}  # fmt: skip
    return out | {"rules": rules, "hyperparameters": opt.hyperparameters if isinstance(opt, PbBO) else None}


def latency_at(n_candidates: int, t: int, repeats: int, bounds: np.ndarray) -> list[float]:
    """Vote -> next proposal time (s) of the ``t``-th vote of PbBO with ``n_candidates``."""
    out = []
    for r in range(repeats):
        wearer = SimulatedWearer.random(1000 + r)
        opt = PbBO(bounds, seed=r, n_candidates=n_candidates)
        a, b = opt.propose()
        for _ in range(t - 1):
            opt.observe(a, b, wearer.vote(a, b))
            a, b = opt.propose()
        pref = wearer.vote(a, b)
        t0 = time.perf_counter()
        opt.observe(a, b, pref)
        opt.propose()
        out.append(time.perf_counter() - t0)
    return out


def memory_of_session(votes: int, bounds: np.ndarray) -> float:
    """Peak Python heap (MB) of a ``votes``-vote PbBO session (tracemalloc)."""
    wearer = SimulatedWearer.random(4242)
    tracemalloc.start()
    opt = PbBO(bounds, seed=0)
    a, b = opt.propose()
    for _ in range(votes):
        opt.observe(a, b, wearer.vote(a, b))
        a, b = opt.propose()
    opt.best()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 1e6


def toy_f(x: np.ndarray) -> np.ndarray:
    """The paper's Appendix C objective on [-10, 10]^4, maximum 0 at (-2, 2, 0, 1)."""
    x = np.atleast_2d(x)
    return -((x[:, 0] + 2) ** 2) - (x[:, 1] - 2) ** 2 - x[:, 2] ** 2 - (x[:, 3] - 1) ** 2


#: App. C's configuration: the paper's model (anchored kernel, fixed theta and sigma_n, raw x,
#: no pair distance) with App. C's beta0 of 0.25 and a beta1 a tenth of it, as in Table 2.
TOY_SETTINGS: dict[str, Any] = {
    k: PAPER_SETTINGS[k] for k in ("kernel", "kernel_space", "theta", "sigma_n", "gamma", "hyperparameters", "min_pair_distance")
} | dict(beta0=0.25, beta1=0.025, adaptive_from_votes=0)


def toy_score(f: float) -> float:
    """The paper's Fig. C.1a score of ``f(best)``: ``100 (f + 5) / 5`` clipped to [0, 100] (0 for any f <= -5)."""
    return float(np.clip(100 * (f + 5) / 5, 0, 100))


def toy_run(adaptive: bool, seed: int, iterations: int, **overrides: Any) -> tuple[float, list[float]]:
    """Toy example: (corr(learned mean, f) at the visited points, ``f(best)`` after each vote).

    ``f`` is 0 at the optimum and about -530 at the farthest corner; :func:`toy_score` maps it
    to the paper's 0-100 scale. ``overrides``: PbBO settings other than :data:`TOY_SETTINGS`.
    """
    bounds = np.array([[-10.0, 10.0]] * 4)
    opt = PbBO(bounds, seed=seed, adaptive_sampling=adaptive, **(TOY_SETTINGS | overrides))
    f_best = []
    for _ in range(iterations):
        a, b = opt.propose()
        fa, fb = toy_f(a)[0], toy_f(b)[0]
        opt.observe(a, b, 1 if fa > fb else (-1 if fb > fa else 0))
        f_best.append(float(toy_f(opt.best())[0]))
    pts = opt.gp.points
    corr = float(np.corrcoef(opt.gp.fit().mu, toy_f(pts))[0, 1])
    return corr, f_best


def summarize(values: list[float]) -> dict[str, float]:
    """Mean, median, worst decile (mean of the lowest 10 %, at least one) and worst of ``values``."""
    v = np.sort(np.asarray(values, dtype=float))
    k = max(1, len(v) // 10)
    return {"mean": float(np.mean(v)), "median": float(np.median(v)), "worst_decile": float(v[:k].mean()), "worst": float(v[0])}


def worst_sessions(results: list[dict[str, Any]], n: int = 3) -> list[dict[str, Any]]:
    """The ``n`` sessions of lowest true VA, lowest first (ties keep the run's order)."""
    return sorted(results, key=lambda r: r["true_va"])[:n]


def paired_difference(results: dict[str, list[dict[str, Any]]], a: str, b: str) -> dict[str, Any]:
    """True VA of method ``a`` minus method ``b`` on the sessions both ran (same wearer, same seed).

    ``mean`` over the sessions (so it equals the difference of the two rows' means on the same
    sessions) and its standard error ``se`` clustered by wearer (None for a single wearer): a
    wearer's sessions share its liking and its votes' noise stream, so the wearers, not the
    sessions, are the independent units. ``se`` is ``sqrt(G / (G - 1) * sum_w r_w^2) / n``
    with ``r_w`` the sum of wearer ``w``'s residuals, ``G`` wearers and ``n`` sessions; with
    as many sessions per wearer it is the standard error of the wearers' mean differences.
    Also in how many sessions ``a`` was ahead, behind or level (within 1e-9).
    """
    ours = {(r["wearer"], r["seed"]): r["true_va"] for r in results[a]}
    pairs = [(r["wearer"], ours[k] - r["true_va"]) for r in results[b] if (k := (r["wearer"], r["seed"])) in ours]
    if not pairs:
        raise ValueError(f"{a!r} and {b!r} share no session")
    d = np.array([x for _, x in pairs])
    who = np.array([w for w, _ in pairs])
    wearers = np.unique(who)
    g, n = len(wearers), len(d)
    residual = d - d.mean()
    sums = np.array([residual[who == w].sum() for w in wearers])
    se = float(np.sqrt(g / (g - 1) * np.sum(sums**2)) / n) if g > 1 else None
    tie = np.abs(d) <= 1e-9
    return {"sessions": n, "wearers": g, "mean": float(d.mean()), "se": se, "ahead": int(np.sum((d > 0) & ~tie)),
            "behind": int(np.sum((d < 0) & ~tie)), "level": int(np.sum(tie))}  # fmt: skip


def _session_job(job: tuple[str, str, int, int, int, int, int, dict[str, Any], int]) -> tuple[str, dict[str, Any]]:
    name, set_name, w, s, n_wearers, votes, n_val, pbbo, first = job
    bounds = SafeBounds().array()
    methods = method_factories(name.startswith("BoTorch"), quiet=True, pbbo=pbbo)
    wearer = wearer_set(set_name, n_wearers, first)[w]
    return name, run_session(methods[name](bounds, s), wearer, bounds, votes, n_val, 1000 * w + s) | {"wearer": w, "seed": s}


def _paired_text(p: dict[str, Any]) -> str:
    se = "n/a" if p["se"] is None else f"{p['se']:.4f}"
    return f"{p['mean']:+.4f} +/- {se} ({p['ahead']}/{p['behind']}/{p['level']} of {p['sessions']})"


def few_sessions(wearers: int, seeds: int, n: int) -> list[tuple[int, int]]:
    """``n`` of the (wearer, seed) sessions for a slow method: seed 0 of every wearer first, then
    seed 1, so that a few sessions still cover many wearers and kinds."""
    return [(w, s) for s in range(seeds) for w in range(wearers)][:n]


def run_set(set_name: str, methods: list[str], args: argparse.Namespace) -> dict[str, list[dict[str, Any]]]:
    """Every method on every (wearer, seed) of ``set_name``; BoTorch on :func:`few_sessions`."""
    runs = [(w, s) for w in range(args.wearers) for s in range(args.seeds)]
    few = few_sessions(args.wearers, args.seeds, args.botorch_sessions)
    jobs = [
        (m, set_name, w, s, args.wearers, args.votes, args.validation, args.pbbo, args.first_wearer)
        for m in methods
        for w, s in (few if m.startswith("BoTorch") else runs)
    ]
    results: dict[str, list[dict[str, Any]]] = {m: [] for m in methods}
    if args.jobs > 1:
        import multiprocessing

        with multiprocessing.get_context("fork").Pool(args.jobs) as pool:
            for i, (name, r) in enumerate(pool.imap(_session_job, jobs, chunksize=1)):
                results[name].append(r)
                _progress(i + 1, len(jobs), f"{set_name}: {name}")
    else:
        for i, job in enumerate(jobs):
            name, r = _session_job(job)
            results[name].append(r)
            _progress(i + 1, len(jobs), f"{set_name}: {name}")
    return results


def print_set(set_name: str, results: dict[str, list[dict[str, Any]]], args: argparse.Namespace) -> dict[str, Any]:
    kinds = WEARER_SETS[set_name]
    n = len(results["PbBO"])
    drawn = f", wearers from {args.first_wearer}" if args.first_wearer else ""
    sessions = f"{args.wearers} wearers x {args.seeds} seeds = {n} sessions, {args.votes} votes each"
    print(f"\n{set_name} wearers ({', '.join(kinds)}){drawn}: {sessions}")
    if args.pbbo:
        print("the PbBO row with " + ", ".join(f"{k}={json.dumps(v)}" for k, v in args.pbbo.items()) + " (other settings: defaults)")
    head = (
        f"{'method':<26} {'true VA mean':>12} {'median':>7} {'worst 10%':>9} {'worst':>6} {'paper VA':>9} {'regret':>7}"
        f" {'vote->next ms (med)':>20}"
    )
    print(head)
    print("-" * len(head))
    out: dict[str, Any] = {}
    for name, rs in results.items():
        tv = summarize([r["true_va"] for r in rs])
        pv = float(np.mean([r["paper_va"] for r in rs]))
        rg = float(np.mean([r["regret"] for r in rs]))
        lat = 1e3 * float(np.median([r["latency_s"][-1] for r in rs]))
        curve = np.mean([r["va_curve"] for r in rs], axis=0).tolist()
        by_kind = {k: float(np.mean([r["true_va"] for r in rs if r["kind"] == k])) for k in kinds if any(r["kind"] == k for r in rs)}
        worst = [{"kind": r["kind"], "wearer": r.get("wearer"), "seed": r.get("seed"), "true_va": r["true_va"]} for r in worst_sessions(rs)]
        out[name] = {"sessions": len(rs), "true_va": tv, "paper_va_mean": pv, "regret_mean": rg, "latency_ms_median_last": lat,
                     "va_curve": curve, "by_kind": by_kind, "worst_sessions": worst,
                     "per_session": [{k: r[k] for k in ("wearer", "seed", "kind", "true_va")} for r in rs]}  # fmt: skip
        label = f"{name} ({len(rs)} sessions)" if len(rs) != n else name
        print(
            f"{label:<26} {tv['mean']:>12.3f} {tv['median']:>7.3f} {tv['worst_decile']:>9.3f} {tv['worst']:>6.3f} {pv:>9.3f} {rg:>7.3f}"
            f" {lat:>20.1f}"
        )
        if name.startswith("BoTorch"):
            ran = {(r["wearer"], r["seed"]) for r in rs}
            same = [r for r in results["PbBO"] if (r["wearer"], r["seed"]) in ran]
            sv = summarize([r["true_va"] for r in same])
            slat = 1e3 * float(np.median([r["latency_s"][-1] for r in same]))
            print(f"{'PbBO on those sessions':<26} {sv['mean']:>12.3f} {sv['median']:>7.3f} {sv['worst_decile']:>9.3f} {sv['worst']:>6.3f}"
                  f" {'':>17} {slat:>20.1f}")  # fmt: skip
            out[name]["pbbo_same_sessions"] = sv
    out["PbBO"]["paired"] = pairs = {m: paired_difference(results, "PbBO", m) for m in results if m != "PbBO"}
    print(
        "PbBO minus each method, same sessions (paired mean +/- standard error clustered by wearer; sessions PbBO ahead/behind/level): "
        + "; ".join(f"{m} {_paired_text(p)}" for m, p in pairs.items())
    )
    print(
        "true VA by kind: "
        + "; ".join(
            f"{m}: " + ", ".join(f"{k} {v:.3f}" for k, v in out[m]["by_kind"].items()) for m in ("PbBO", "No-W (GP-UCB)") if m in out
        )
    )
    print(
        "PbBO's worst sessions: "
        + "; ".join(f"{w['kind']} (wearer {w['wearer']}, seed {w['seed']}) {w['true_va']:.3f}" for w in out["PbBO"]["worst_sessions"])
    )
    protocol = replace(load_pbbo_config().protocol, votes=args.votes, stopping=args.stopping)
    out["PbBO"]["stopping"] = print_stopping(set_name, results["PbBO"], args.stopping, protocol)
    out["PbBO"]["per_session"] = [
        {k: r[k] for k in ("wearer", "seed", "kind", "true_va", "va_curve", "recs", "p_beats", "eva", "wins")} for r in results["PbBO"]
    ]
    if "No-W (GP-UCB)" in results and args.at_votes <= args.votes:
        out["PbBO"]["at_votes"] = print_at_votes(set_name, results, args.at_votes)
    rules = {rule: summarize([r["rules"][rule] for r in results["PbBO"]]) for rule in RULES}
    out["PbBO"]["rules"] = rules
    print(
        "PbBO recommendation rule, same sessions and votes: "
        + "; ".join(f"{rule} {v['mean']:.3f} (worst 10% {v['worst_decile']:.3f}, worst {v['worst']:.3f})" for rule, v in rules.items())
    )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo bench pbbo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--part",
        choices=("all", "wearers", "speed", "latency"),
        default="all",
        help="wearers: the two tables, latency, memory, toy; speed: speed-aware sessions; latency: the latency line alone",
    )
    ap.add_argument("--sets", nargs="+", choices=tuple(WEARER_SETS), default=list(WEARER_SETS), help="wearer sets to run")
    ap.add_argument("--wearers", type=int, default=24, help="simulated wearers per set (kinds cycle)")
    ap.add_argument(
        "--seeds",
        type=int,
        default=8,
        help="optimizer seeds per wearer (8: 192 sessions a set, paired differences' standard errors 0.001-0.003; 2: half the time)",
    )
    ap.add_argument(
        "--first-wearer",
        type=int,
        default=0,
        help="draw the wearers from number N on instead of 0: other wearers of the same kinds, none shared with the default draw"
        " (N from the wearer count to 50000 minus it)",
    )
    ap.add_argument("--votes", type=int, default=20, help="votes per session (the stopping rule's maximum)")
    ap.add_argument("--at-votes", type=int, default=10, help="also report PbBO against No-W, by kind, after this many votes")
    ap.add_argument(
        "--methods", nargs="+", default=None, metavar="NAME", help="run only these rows of the wearers' tables (default: all; PbBO always)"
    )
    ap.add_argument(
        "--stopping",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a key of protocol.stopping other than pbbo.yaml's (jnd_nm=0.5, settled_votes=3, rule=fixed)",
    )
    ap.add_argument("--validation", type=int, default=5)
    ap.add_argument("--latency-repeats", type=int, default=10)
    ap.add_argument("--toy-iterations", type=int, default=40)
    ap.add_argument("--no-botorch", action="store_true", help="skip the BoTorch row even if botorch is installed")
    ap.add_argument(
        "--botorch-sessions",
        type=int,
        default=8,
        help="BoTorch is slow (~0.3 s per vote): run it on N sessions of each set (seed 0 of the first N wearers, then seed 1, ...)",
    )
    ap.add_argument("--speed-wearers", type=int, default=24, help="wearers per set in the speed-aware part")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes for the sessions (latency columns are then under load)")
    ap.add_argument("--out", type=Path, default=Path("runs/bench"))
    ap.add_argument(
        "--pbbo",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="(with --part wearers) a PbBO row setting other than its default, VALUE in JSON (beta0=6, theta_factors=[0.5,1])",
    )
    args = ap.parse_args(argv)
    args.pbbo = parse_overrides(args.pbbo, ap.error)
    args.stopping = parse_stopping(args.stopping, ap.error)
    if args.pbbo and args.part != "wearers":
        ap.error("--pbbo sets the PbBO row of the wearers' tables only: use it with --part wearers")
    counts = [args.wearers, args.seeds, args.votes, args.speed_wearers, args.jobs, args.latency_repeats]
    counts += [args.botorch_sessions, args.at_votes]
    if min(counts) < 1:
        ap.error("--wearers, --seeds, --votes, --at-votes, --speed-wearers, --jobs, --latency-repeats and --botorch-sessions must be >= 1")
    if args.validation < 0:
        ap.error("--validation must be >= 0")
    n_max = max(args.wearers, args.speed_wearers)
    if args.first_wearer and not n_max <= args.first_wearer <= SEED_BLOCK - n_max:
        ap.error(
            f"--first-wearer must be 0 or from {n_max} to {SEED_BLOCK - n_max}: its wearers must be none of the default"
            f" draw's (0 to {n_max - 1}) and none of the other part's; got {args.first_wearer}"
        )
    bounds = SafeBounds().array()
    report: dict[str, Any] = {"config": vars(args) | {"out": str(args.out), "stopping": to_dict(args.stopping)}, "sets": {}}
    if args.part in ("all", "wearers"):
        methods = list(method_factories(not args.no_botorch))
        if args.methods is not None:
            unknown = [m for m in args.methods if m not in methods]
            if unknown:
                ap.error(f"--methods: {unknown[0]!r} is not a row (rows: {', '.join(repr(m) for m in methods)})")
            methods = [m for m in methods if m == "PbBO" or m in args.methods]
        for set_name in args.sets:
            results = run_set(set_name, methods, args)
            report["sets"][set_name] = print_set(set_name, results, args)
    if args.part in ("all", "wearers", "latency"):
        lat2k = latency_at(2000, args.votes, args.latency_repeats, bounds)
        lat20k = latency_at(20000, args.votes, args.latency_repeats, bounds)
        report["latency_ms"] = {
            "t": args.votes,
            "2000_candidates": {"median": 1e3 * float(np.median(lat2k)), "p95": 1e3 * float(np.percentile(lat2k, 95))},
            "20000_candidates": {"median": 1e3 * float(np.median(lat20k)), "p95": 1e3 * float(np.percentile(lat20k, 95))},
        }
        report["memory_mb_100_votes"] = mem100 = memory_of_session(100, bounds)
        lm = report["latency_ms"]
        print(
            f"\nPbBO vote -> next proposal at t={args.votes}: 2,000 candidates median {lm['2000_candidates']['median']:.1f} ms"
            f" p95 {lm['2000_candidates']['p95']:.1f} ms; 20,000 candidates median {lm['20000_candidates']['median']:.1f} ms"
            f" p95 {lm['20000_candidates']['p95']:.1f} ms"
        )
        print(f"100-vote session peak Python heap (tracemalloc): {mem100:.1f} MB")
    if args.part in ("all", "wearers"):
        toy = {k: [toy_run(k == "PbBO", s, args.toy_iterations) for s in range(5)] for k in ("PbBO", "No-W (GP-UCB)")}
        report["toy"] = {}
        for k, rs in toy.items():
            corr = float(np.mean([c for c, _ in rs]))
            f_curve = np.mean([f for _, f in rs], axis=0)
            score_curve = [float(np.mean([toy_score(f[i]) for _, f in rs])) for i in range(len(f_curve))]
            report["toy"][k] = {
                "corr_mean_vs_f": corr,
                "final_f_best": float(f_curve[-1]),
                "final_score": score_curve[-1],
                "f_best_curve": f_curve.tolist(),
                "score_curve": score_curve,
            }
            print(
                f"toy (App. C, {args.toy_iterations} votes, 5 seeds) {k:<15} corr(learned mean, f) at visited points {corr:.3f}"
                f" (paper 0.98); final f(best) {f_curve[-1]:.1f} (0 at the optimum), score {score_curve[-1]:.1f}/100"
                " (the paper's scale: 0 for f <= -5)"
            )
    if args.part in ("all", "speed"):
        report["speed"] = {}
        for set_name in args.sets:
            speed_results = run_speed_set(set_name, args.speed_wearers, args.votes, args.jobs, bounds, args.first_wearer, args.stopping)
            report["speed"][set_name] = print_speed(set_name, speed_results, args.votes, first=args.first_wearer)
            report["speed"][set_name]["stopping"] = print_stopped(set_name, speed_results, shipped_protocol(args.votes, args.stopping))
            report["speed"][set_name]["per_wearer"] = [
                {"kind": r["kind"], "aware": [{k: a[k] for k in ("speed", "curve", "recs", "p_beats")} for a in r["aware"]]}
                for r in speed_results
            ]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_pbbo.json").write_text(json.dumps(report, indent=1))
    if report["sets"]:
        _plot(report, args.out / "bench_pbbo.png")
        print(f"wrote {args.out / 'bench_pbbo.json'} and {args.out / 'bench_pbbo.png'}")
    else:
        print(f"wrote {args.out / 'bench_pbbo.json'}")
    return 0


def _plot(report: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sets = list(report["sets"])
    fig, axes = plt.subplots(1, len(sets) + 1, figsize=(5.5 * (len(sets) + 1), 4))
    for ax, set_name in zip(axes, sets):
        for name, m in report["sets"][set_name].items():
            ax.plot(np.arange(1, len(m["va_curve"]) + 1), m["va_curve"], label=name)
        ax.set(xlabel="votes", ylabel="true validation accuracy", title=f"{set_name} wearers (cf. paper Fig. A.2a)", ylim=(0.4, 1.0))
        ax.legend(fontsize=8)
    for name, m in report["toy"].items():
        axes[-1].plot(np.arange(1, len(m["f_best_curve"]) + 1), m["f_best_curve"], label=name)
    axes[-1].set(xlabel="iterations", ylabel="f(best) (0 at the optimum)", title="Toy example (paper App. C)", yscale="symlog")
    axes[-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())

"""Few-vote variants of PbBO on the tuning wearers: true VA after 6, 8, 10, 12 and 20 votes.

Usage: .venv/bin/python docs/measurements/2026-12-23-pbbo-few-votes.py VARIANTS_JSON [FIRST_WEARER] [OUT_JSON]

VARIANTS_JSON: a list of {"name": ..., "over": {PbBO settings}, "pop": K, "scale": s, "rules": true}.
``over`` replaces PbBO's defaults (as ``exo bench pbbo --pbbo``); ``pop: K`` adds a population
prior of K pseudo-votes from 50 tuning-kind wearers outside the benchmark (wearers 20000-20049):
uniform pairs, each won by the profile of higher mean utility, at ``scale`` x sigma_n, and the
population-best of 4,000 uniform profiles as the start; ``rules`` also records the ``mean`` and
``lcb`` recommendations at those votes. 24 tuning wearers x 2 seeds (the benchmark's sessions:
``exo bench pbbo --sets tuning --seeds 2``), two worker processes. Prints, per variant and
vote count, mean / worst decile / worst, then each variant minus the first, paired over the
same sessions with the standard error clustered by wearer.
"""

from __future__ import annotations

import json
import multiprocessing
import sys
from typing import Any

import numpy as np

from exo_pbbo import sampling
from exo_pbbo.optimizer import PbBO
from exo_pbbo.validation import true_validation_accuracy
from exo_pbbo.vote_prior import VotePrior
from exo_pbbo.wearers import wearer_set
from exo_protocol.safe_bounds import SafeBounds

B = SafeBounds().array()
N_WEARERS, N_SEEDS, VOTES, AT = 24, 2, 20, (6, 8, 10, 12, 20)


def population_prior(k: int, scale: float) -> VotePrior:
    ws = wearer_set("tuning", 50, 20000)
    x = sampling.uniform(B, 4000, np.random.default_rng(5))
    u = np.mean([w.utility(x) for w in ws], axis=0)
    votes = [(x[2 * i], x[2 * i + 1], 1 if u[2 * i] > u[2 * i + 1] else -1, scale) for i in range(k)]
    return VotePrior(votes, x_start=x[int(np.argmax(u))])


def job(a: tuple[dict[str, Any], int, int, int]) -> tuple[str, int, int, str, list[float], dict[str, list[float]]]:
    var, w, s, first = a
    wearer = wearer_set("tuning", N_WEARERS, first)[w]
    prior = population_prior(var["pop"], var.get("scale", 3.0)) if "pop" in var else None
    opt = PbBO(B, seed=s, prior=prior, **var.get("over", {}))
    x0, x1 = opt.propose()
    curve: list[float] = []
    extra: dict[str, list[float]] = {}
    for _ in range(VOTES):
        opt.observe(x0, x1, wearer.vote(x0, x1))
        x0, x1 = opt.propose()
        curve.append(true_validation_accuracy(wearer.utility, opt.best(), B))
        if var.get("rules") and opt.t in AT:
            kept = opt.config
            for rule in ("mean", "lcb"):
                opt.settings["recommend"] = rule
                extra.setdefault(rule, []).append(true_validation_accuracy(wearer.utility, opt.best(), B))
            opt.config = kept
    return var["name"], w, s, wearer.kind, curve, extra


def main() -> None:
    variants = json.loads(sys.argv[1])
    first = int(sys.argv[2]) if len(sys.argv) > 2 else 0
    jobs = [(v, w, s, first) for v in variants for w in range(N_WEARERS) for s in range(N_SEEDS)]
    res: dict[str, list[tuple[int, int, str, list[float]]]] = {}
    with multiprocessing.get_context("fork").Pool(2) as pool:
        for name, w, s, kind, curve, extra in pool.imap(job, jobs):
            res.setdefault(name, []).append((w, s, kind, curve))
            for rule, vals in extra.items():
                full = [float("nan")] * VOTES
                for t, v in zip(AT, vals):
                    full[t - 1] = v
                res.setdefault(f"{name} rec={rule}", []).append((w, s, kind, full))
    for name, rs in res.items():
        c = np.array([r[3] for r in rs])
        cells = []
        for t in AT:
            v = np.sort(c[:, t - 1])
            k = max(1, len(v) // 10)
            cells.append(f"@{t} {v.mean():.4f}/{v[:k].mean():.3f}/{v[0]:.3f}")
        print(f"{name:<28} " + "  ".join(cells))
    base = {(w, s): c for w, s, _, c in res[variants[0]["name"]]}
    print(f"minus {variants[0]['name']!r}, paired, standard error clustered by wearer:")
    for name, rs in res.items():
        cells = []
        for t in AT:
            d = np.array([c[t - 1] - base[(w, s)][t - 1] for w, s, _, c in rs])
            who = np.array([w for w, _, _, _ in rs])
            g = np.unique(who)
            r = d - d.mean()
            se = np.sqrt(len(g) / (len(g) - 1) * sum(r[who == x].sum() ** 2 for x in g)) / len(d)
            cells.append(f"@{t} {d.mean():+.4f} +/- {se:.4f}")
        print(f"{name:<28} " + "  ".join(cells))
    if len(sys.argv) > 3:
        with open(sys.argv[3], "w") as f:
            json.dump(res, f)


if __name__ == "__main__":
    main()

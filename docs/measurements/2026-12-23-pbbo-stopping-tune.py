"""Choose the stopping rule's constants on the tuning wearers from what `exo bench pbbo` recorded.

Usage: .venv/bin/python docs/measurements/2026-12-23-pbbo-stopping-tune.py WEARERS_JSON SPEED_JSON

WEARERS_JSON: a `bench_pbbo.json` of `--part wearers --sets tuning` (PbBO's sessions from scratch,
with the recommendation and P(beats next) after each vote); SPEED_JSON: one of `--part speed
--sets tuning` (the speed-aware chains at 20 votes, the same per vote). The rule never changes a
proposal, so each setting is replayed on the same sessions: votes used and true VA at the stop.
On the speed-aware chains this is an approximation (there the next speed's prior came from all
20 votes, not from the votes the rule let happen); the chain that really stops is measured by
the benchmark itself. Prints every setting that meets the targets on both, fewest mean votes first.
"""

from __future__ import annotations

import itertools
import json
import sys

import numpy as np

from exo_pbbo.settings import StoppingSettings
from exo_pbbo.stopping import curve_distance_nm, settled_decision

MAX = 20


def distances(recs: list[list[float]]) -> np.ndarray:
    n = len(recs)
    d = np.zeros((n, n))
    for i in range(n):
        for j in range(i):
            d[i, j] = d[j, i] = curve_distance_nm(recs[i], recs[j])
    return d


def settled_counts(d: np.ndarray, jnd: float) -> list[int]:
    """settled_for after each vote, from the distance matrix (the same definition)."""
    out = []
    for t in range(len(d)):
        k = 0
        while k < t and d[t, t - 1 - k] <= jnd:
            k += 1
        out.append(k)
    return out


def stop_at(counts: list[int], ps: list[float], s: StoppingSettings) -> int:
    for t in range(1, MAX + 1):
        if settled_decision(t, counts[t - 1], ps[t - 1], s, MAX).stop:
            return t
    return MAX


def clustered_se(d: np.ndarray, who: np.ndarray) -> float:
    g = np.unique(who)
    r = d - d.mean()
    sums = np.array([r[who == w].sum() for w in g])
    return float(np.sqrt(len(g) / (len(g) - 1) * np.sum(sums**2)) / len(d))


def row_text(r: tuple) -> str:
    """One grid row: the setting | from scratch | second speed | third speed."""
    scratch = f"{r[4]:>4.1f} {r[5]:>5.2f}, {r[6]:.4f} {r[7]:.3f}, {r[8]:+.4f} +/- {r[9]:.4f}"
    second = f"{r[10]:>4.1f}, {r[11]:.4f} {r[15]:+.4f}"
    third = f"{r[12]:>4.1f}, {r[13]:.4f} {r[14]:.3f} {r[16]:+.4f}"
    return f"{r[0]:>4} {r[1]} {r[2]:>4} {r[3]:>2} | {scratch} | {second} | {third}"


def signals(wearers: list[dict]) -> None:
    """How well what the model knows after vote t predicts what the session still gains by 20:
    correlation over sessions of each signal with ``VA(20) - VA(t)``."""
    va = np.array([r["va_curve"] for r in wearers])
    gain = va[:, MAX - 1 : MAX] - va
    for name in ("p_beats", "eva", "wins"):
        x = np.array([r[name] for r in wearers], dtype=float)
        cells = ", ".join(f"t={t} {np.corrcoef(x[:, t - 1], gain[:, t - 1])[0, 1]:+.2f}" for t in (6, 8, 10, 12))
        print(f"corr({name} after vote t, VA(20) - VA(t)): {cells}")
    steps = [curve_distance_nm(r["recs"][t], r["recs"][t - 1]) for r in wearers for t in range(10, MAX) if r["va_curve"][t] >= 0.99]
    q = np.percentile(steps, [25, 50, 75])
    print(f"recommendation's move per vote from vote 11 on, true VA >= 0.99: quartiles {q[0]:.2f} / {q[1]:.2f} / {q[2]:.2f} Nm")
    print("mean true VA after t votes: " + ", ".join(f"t={t} {va[:, t - 1].mean():.4f}" for t in (6, 8, 10, 12, 14, 20)))


def main() -> None:
    wearers = json.load(open(sys.argv[1]))["sets"]["tuning"]["PbBO"]["per_session"]
    signals(wearers)
    chains = json.load(open(sys.argv[2]))["speed"]["tuning"]["per_wearer"] if len(sys.argv) > 2 else []
    scratch = [(distances(r["recs"]), r["p_beats"], r["va_curve"], r["wearer"]) for r in wearers]
    third = [(distances(a["recs"]), a["p_beats"], a["curve"][1:]) for c in chains for a in c["aware"][2:]]
    second = [(distances(a["recs"]), a["p_beats"], a["curve"][1:]) for c in chains for a in c["aware"][1:2]]
    rows = []
    grid = itertools.product((0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.2), (2, 3, 4, 5, 6), (0.5, 0.6, 0.7, 0.8, 0.9), (4, 5, 6, 8))
    for jnd, k, p, mn in grid:
        s = StoppingSettings(jnd_nm=jnd, settled_votes=k, p_beats=p, min_votes=mn)
        used = np.array([stop_at(settled_counts(d, jnd), ps, s) for d, ps, _, _ in scratch])
        va = np.array([c[n - 1] for (_, _, c, _), n in zip(scratch, used)])
        full = np.array([c[MAX - 1] for _, _, c, _ in scratch])
        loss = full - va
        se = clustered_se(loss, np.array([w for *_, w in scratch]))
        u3 = [stop_at(settled_counts(d, jnd), ps, s) for d, ps, _ in third]
        va3 = [c[n - 1] for (_, _, c), n in zip(third, u3)]
        u2 = [stop_at(settled_counts(d, jnd), ps, s) for d, ps, _ in second]
        va2 = [c[n - 1] for (_, _, c), n in zip(second, u2)]
        loss2 = float(np.mean([c[MAX - 1] for _, _, c in second]) - np.mean(va2)) if chains else 0.0
        loss3 = float(np.mean([c[MAX - 1] for _, _, c in third]) - np.mean(va3)) if chains else 0.0
        if not chains:  # the wearers' sessions alone
            u2 = u3 = [0]
            va2 = va3 = [1.0]
        rows.append((jnd, k, p, mn, float(np.median(used)), float(np.mean(used)), float(va.mean()), float(va.min()), float(loss.mean()), se,
                     float(np.median(u2)), float(np.mean(va2)), float(np.median(u3)), float(np.mean(va3)), float(np.min(va3)),
                     loss2, loss3))  # fmt: skip
    ok = [r for r in rows if r[4] <= 10 and r[6] >= 0.985 and r[7] >= 0.93 and r[8] <= 0.005 and r[12] <= 6 and r[13] >= 0.985]
    print(f"{len(ok)} of {len(rows)} settings meet all the targets on the tuning wearers")
    ok = [r for r in rows if r[6] >= 0.985 and r[8] <= 0.005 and r[15] <= 0.005 and r[16] <= 0.005]
    print(
        f"{len(ok)} meet the quality targets (VA mean >= 0.985 and loss <= 0.005 from scratch, loss <= 0.005 at the"
        " 2nd and 3rd speeds); fewest mean votes from scratch first:"
    )
    head = "jnd_nm k p_beats min | scratch: votes median mean, VA mean worst, loss +/- se | 2nd speed: median, VA, loss"
    head += " | 3rd: median, VA mean worst, loss"
    print(head)
    for r in sorted(ok, key=lambda r: (r[5], r[8]))[:25]:
        print(row_text(r))
    ref = next(r for r in rows if r[:4] == (0.4, 5, 0.7, 6))
    worst20 = min(c[MAX - 1] for _, _, c, _ in scratch)
    near = [r for r in rows if r[15] <= ref[15] + 0.002 and r[16] <= ref[16] + 0.002]
    ok = [r for r in near if r[6] >= 0.985 and r[8] <= 0.005 and r[7] >= worst20 - 1e-9]
    print(
        f"{len(ok)} keep mean VA >= 0.985, loss <= 0.005 and the worst session at its 20-vote value ({worst20:.4f}) from scratch,"
        " with losses at the 2nd and 3rd speed within 0.002 of 0.4 Nm / 5 votes / p 0.7's; fewest mean votes first:"
    )
    for r in sorted(ok, key=lambda r: (r[5], r[8]))[:10]:
        print(row_text(r))
    print("the shipped default and its neighbours (jnd_nm 0.3 / 0.4 / 0.6, settled_votes 3 / 4 / 5, min_votes 6):")
    for r in rows:
        if r[0] in (0.3, 0.4, 0.6) and r[1] in (3, 4, 5) and r[3] == 6:
            print(row_text(r))


if __name__ == "__main__":
    main()

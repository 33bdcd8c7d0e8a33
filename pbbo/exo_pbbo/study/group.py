"""Group statistics across wearers: per outcome, speed and condition the subjects' mean, SD
and confidence interval; per comparison (a condition against No Exo or Assist Off at the
same speed) the paired reductions with their tests.

Sign convention, everywhere in the study's tables and figures: **reduction = positive**.
A subject's reduction is ``100 (baseline - value) / baseline`` %, so 15 % means 15 % lower
than the baseline and -5 % means 5 % higher.

Each subject contributes one value per (outcome, speed, condition): the mean over their
trials and sessions. A comparison uses the subjects with both values (paired):

* the mean, SD and confidence interval (Student's t, ``n - 1`` degrees of freedom) of the
  subjects' reductions in %;
* a paired t-test (``scipy.stats.ttest_rel``) and a Wilcoxon signed-rank test
  (``scipy.stats.wilcoxon``, exact for small n without ties) of baseline against value,
  both two-sided;
* Cohen's d_z: the mean of the paired differences ``baseline - value`` over their SD
  (positive for a reduction);
* Holm's step-down correction of each test's p-values within a family: one outcome family
  (metabolic rate; heart rate; RMS EMG of every muscle; ...) and one comparison, across its
  speeds and muscles.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from exo_pbbo.study.mechanics import UNITS as MECHANICS
from exo_pbbo.study.tidy import Row, outcome_family, subject_means, unit_of

NO_EXO, ASSIST_OFF, ASSIST_ON = "No Exo", "Assist Off", "Assist On"
BASELINES = (NO_EXO, ASSIST_OFF)
T_TEST = "paired t-test"
WILCOXON = "Wilcoxon signed-rank"


@dataclass(frozen=True)
class Descriptive:
    """One outcome at one speed in one condition, across subjects."""

    outcome: str
    unit: str
    speed_mps: float | None
    condition: str
    n: int
    mean: float
    sd: float  # across subjects (ddof 1); nan for one subject
    ci: tuple[float, float]  # the mean's confidence interval (nan for one subject)
    values: dict[str, float]  # wearer -> their mean


@dataclass(frozen=True)
class Comparison:
    """A condition against a baseline at one speed: the paired reductions and their tests."""

    outcome: str
    unit: str
    speed_mps: float | None
    condition: str
    baseline: str
    n: int
    reduction_pct: dict[str, float]  # wearer -> %, positive = lower than the baseline
    mean_pct: float
    sd_pct: float
    ci_pct: tuple[float, float]
    mean_diff: float  # outcome's unit, mean of (baseline - value): positive = a reduction
    d_z: float  # Cohen's d_z of the paired differences (baseline - value)
    p_t: float  # paired t-test, two-sided
    p_wilcoxon: float  # Wilcoxon signed-rank, two-sided
    p_t_holm: float = math.nan  # Holm-adjusted within the family
    p_wilcoxon_holm: float = math.nan

    @property
    def family(self) -> str:
        return outcome_family(self.outcome)


@dataclass(frozen=True)
class GroupResult:
    descriptives: list[Descriptive]
    comparisons: list[Comparison]
    wearers: list[str]
    ci_level: float
    alpha: float


def mean_ci(x: np.ndarray, level: float) -> tuple[float, float, tuple[float, float]]:
    """Mean, SD (ddof 1) and the mean's ``level`` confidence interval (Student's t)."""
    from scipy import stats

    n = len(x)
    m = float(np.mean(x))
    if n < 2:
        return m, math.nan, (math.nan, math.nan)
    sd = float(np.std(x, ddof=1))
    half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * sd / math.sqrt(n)
    return m, sd, (m - half, m + half)


def paired_tests(base: np.ndarray, value: np.ndarray) -> tuple[float, float, float]:
    """(d_z, p of the paired t-test, p of the Wilcoxon signed-rank test), two-sided; nan where undefined
    (fewer than two pairs; no spread in the differences; all differences zero)."""
    from scipy import stats

    d = base - value
    if len(d) < 2:
        return math.nan, math.nan, math.nan
    sd = float(np.std(d, ddof=1))
    d_z = float(np.mean(d)) / sd if sd > 0 else math.nan
    with warnings.catch_warnings():  # a degenerate sample gives nan, said as "n/a" in the tables
        warnings.simplefilter("ignore")
        p_t = float(stats.ttest_rel(base, value).pvalue) if sd > 0 else math.nan
        try:
            p_w = float(stats.wilcoxon(base, value).pvalue) if np.any(d != 0) else math.nan
        except ValueError:
            p_w = math.nan
    return d_z, p_t, p_w


def holm(p: list[float]) -> list[float]:
    """Holm's step-down adjusted p-values (nan stays nan and is not counted)."""
    idx = [i for i, v in enumerate(p) if not math.isnan(v)]
    order = sorted(idx, key=lambda i: p[i])
    m = len(order)
    out = [math.nan] * len(p)
    running = 0.0
    for k, i in enumerate(order):
        running = max(running, min(1.0, (m - k) * p[i]))
        out[i] = running
    return out


def _speed_key(v: float | None) -> tuple[bool, float]:
    return (v is None, v or 0.0)


def group_stats(rows: list[Row], ci_level: float = 0.95, alpha: float = 0.05) -> GroupResult:
    """Every outcome, speed and condition across the wearers in ``rows`` (the long table)."""
    from exo_pbbo.study.report import ORDER

    means = subject_means(rows)
    wearers = sorted({r.wearer for r in rows})
    cells: dict[tuple[str, float | None, str], dict[str, float]] = {}
    for (who, outcome, speed, cond), value in means.items():
        cells.setdefault((outcome, speed, cond), {})[who] = value
    desc = []
    for (outcome, speed, cond), vals in sorted(cells.items(), key=lambda kv: (kv[0][0], _speed_key(kv[0][1]), ORDER.get(kv[0][2], 9))):
        y = np.array([vals[w] for w in sorted(vals)])
        m, sd, ci = mean_ci(y, ci_level)
        desc.append(Descriptive(outcome, unit_of(outcome), speed, cond, len(y), m, sd, ci, dict(sorted(vals.items()))))
    comps = []
    for (outcome, speed, cond), vals in sorted(cells.items(), key=lambda kv: (kv[0][0], _speed_key(kv[0][1]), ORDER.get(kv[0][2], 9))):
        if outcome in MECHANICS:  # what the exo did: described, not a reduction to test
            continue
        for base in BASELINES:
            if cond == NO_EXO or cond == base or (outcome, speed, base) not in cells:
                continue
            bvals = cells[(outcome, speed, base)]
            pairs = sorted(w for w in vals if w in bvals and bvals[w] != 0)
            if not pairs:
                continue
            b = np.array([bvals[w] for w in pairs])
            x = np.array([vals[w] for w in pairs])
            pct = 100.0 * (b - x) / b
            m, sd, ci = mean_ci(pct, ci_level)
            d_z, p_t, p_w = paired_tests(b, x)
            comps.append(Comparison(outcome, unit_of(outcome), speed, cond, base, len(pairs), dict(zip(pairs, pct.tolist())), m, sd, ci,
                                    float(np.mean(b - x)), d_z, p_t, p_w))  # fmt: skip
    return GroupResult(desc, _holm_by_family(comps), wearers, ci_level, alpha)


def _holm_by_family(comps: list[Comparison]) -> list[Comparison]:
    """Each comparison with its Holm-adjusted p-values: a family is (outcome family, condition, baseline),
    across speeds and muscles."""
    from dataclasses import replace

    fams: dict[tuple[str, str, str], list[int]] = {}
    for i, c in enumerate(comps):
        fams.setdefault((c.family, c.condition, c.baseline), []).append(i)
    out = list(comps)
    for idx in fams.values():
        pt = holm([comps[i].p_t for i in idx])
        pw = holm([comps[i].p_wilcoxon for i in idx])
        for i, a, b in zip(idx, pt, pw):
            out[i] = replace(comps[i], p_t_holm=a, p_wilcoxon_holm=b)
    return out


def p_text(p: float) -> str:
    """A p-value as tables print it: ``p = 0.031``, ``p < 0.001``, or ``p n/a`` when undefined."""
    if math.isnan(p):
        return "p n/a"
    return "p < 0.001" if p < 0.001 else f"p = {p:.3f}"

"""``exo study group``: the study's results across wearers, as a results section prints them.

Written into the output folder:

* ``group.md``: the sign convention (stated once), per outcome the paper's layout (a row per
  speed: mean +- SD per condition, the reductions of Assist On with their tests), then every
  condition's n, mean, SD and CI, every paired comparison (mean reduction, CI, d_z, paired
  t-test and Wilcoxon p, each Holm-adjusted, the test named beside every p-value), each
  subject's reductions and every warning;
* ``long.csv`` / ``long.parquet``: the long table (see :mod:`exo_pbbo.study.tidy`);
* ``wide.csv``: a row per wearer;
* ``group_descriptives.csv``, ``group_comparisons.csv``, ``subject_reductions.csv``;
* ``group_metabolic_heart_rate.png``: a panel per outcome and speed: a bar per condition
  (mean, SD whiskers), each subject's values as points joined by lines across conditions,
  the Assist On reductions written above the highest whisker or point;
* ``group_emg.png``: the same for the RMS EMG of each muscle;
* ``group_mechanics.png``: the exo's interaction torque and power over the gait cycle per
  worn condition, the mean across subjects with their SD shaded (a column per speed).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from exo_pbbo.study.group import ASSIST_ON, BASELINES, T_TEST, WILCOXON, Comparison, Descriptive, GroupResult, p_text
from exo_pbbo.study.markdown import table
from exo_pbbo.study.mechanics import UNITS as MECHANICS
from exo_pbbo.study.report import ORDER, CycleLine, _colour, _speed_label, draw_cycle_mechanics
from exo_pbbo.study.tidy import Curves, Row, write_long_csv, write_long_parquet, write_wide_csv

SIGN = ("Sign convention: **reduction = positive**. A reduction is 100 (baseline - value) / baseline %, per subject"
        " against the same subject's baseline at the same speed; 15 % means 15 % lower than the baseline, -5 % means 5 % higher."
        " Cohen's d_z is the mean of the paired differences (baseline - value) over their SD:"
        " positive for a reduction too.")  # fmt: skip

#: the fraction of a panel's height each reduction label takes (above every whisker and point)
LABEL_BAND = 0.13
#: where each subject's points sit beside their bar's centre (the whisker), in bar spacings
POINTS_DX = 0.18
TITLES = {"metabolic_rate": "Metabolic rate (W/kg, Brockway)", "heart_rate": "Heart rate (bpm)"}


def title(outcome: str) -> str:
    if outcome in TITLES:
        return TITLES[outcome]
    for fam, what in (("emg_rms_", "RMS EMG (mean A_t)"), ("emg_peak_", "peak excitation"), ("emg_integral_", "excitation integral")):
        if outcome.startswith(fam):
            unit = "uV %" if fam == "emg_integral_" else "uV"
            return f"{outcome[len(fam) :]} {what} ({unit})"
    return outcome


def _outcomes(g: GroupResult) -> list[str]:
    """The wearer's outcomes (the exo's mechanics are apart: :func:`mechanics_table`)."""
    names = sorted({d.outcome for d in g.descriptives if d.outcome not in MECHANICS})
    first = [o for o in ("metabolic_rate", "heart_rate") if o in names]
    return first + [o for o in names if o.startswith("emg_rms_")] + [o for o in names if o not in first and not o.startswith("emg_rms_")]


def _speeds(g: GroupResult, outcome: str | None = None) -> list[float | None]:
    return sorted({d.speed_mps for d in g.descriptives if outcome is None or d.outcome == outcome}, key=lambda v: (v is None, v or 0.0))


def _conditions(g: GroupResult) -> list[str]:
    return sorted({d.condition for d in g.descriptives}, key=lambda n: (ORDER.get(n, 9), n))


def _num(v: float, digits: int) -> str:
    return "n/a" if math.isnan(v) else f"{v:.{digits}f}"


def _digits(outcome: str) -> int:
    return 2 if outcome == "metabolic_rate" else 1


def _p(c: Comparison) -> str:
    return f"{T_TEST} {p_text(c.p_t)} (Holm: {p_text(c.p_t_holm)}); {WILCOXON} {p_text(c.p_wilcoxon)} (Holm: {p_text(c.p_wilcoxon_holm)})"


def write_group_report(g: GroupResult, rows: list[Row], out: str | Path, warnings: list[str] | None = None,
                       progress: Callable[[int, int, str], None] | None = None, curves: Curves | None = None) -> list[Path]:  # fmt: skip
    """Write every file of the group report into ``out``; returns the files written. ``curves``:
    the wearers' mechanics over the gait cycle (``group_mechanics.png``)."""
    import matplotlib

    matplotlib.use("Agg")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    steps: list[tuple[str, Callable[[], Path | None]]] = [
        ("long.csv", lambda: write_long_csv(rows, out / "long.csv")),
        ("long.parquet", lambda: write_long_parquet(rows, out / "long.parquet")),
        ("wide.csv", lambda: write_wide_csv(rows, out / "wide.csv")),
        ("group_descriptives.csv", lambda: _descriptives_csv(g, out / "group_descriptives.csv")),
        ("group_comparisons.csv", lambda: _comparisons_csv(g, out / "group_comparisons.csv")),
        ("subject_reductions.csv", lambda: _subject_csv(g, out / "subject_reductions.csv")),
        ("group_metabolic_heart_rate.png", lambda: group_figure(g, [o for o in ("metabolic_rate", "heart_rate") if o in _outcomes(g)],
                                                                out / "group_metabolic_heart_rate.png")),
        ("group_emg.png", lambda: group_figure(g, [o for o in _outcomes(g) if o.startswith("emg_rms_")], out / "group_emg.png")),
        ("group_mechanics.png", lambda: mechanics_figure(curves or {}, out / "group_mechanics.png")),
    ]  # fmt: skip
    files: list[Path] = []
    warns = list(warnings or [])
    for i, (name, write) in enumerate(steps, start=1):
        f = write()
        if f is not None:
            files.append(f)
        elif name == "long.parquet":
            warns.append("long.parquet not written: Parquet needs pyarrow (pip install 'exo-pbbo[parquet]')")
        if progress is not None:
            progress(i, len(steps) + 1, name)
    files.append(_markdown(g, out / "group.md", [f for f in files if f.suffix == ".png"], warns))
    if progress is not None:
        progress(len(steps) + 1, len(steps) + 1, "group.md")
    return files


# --- tables ----------------------------------------------------------------------------------
def _mean_sd(d: Descriptive | None, digits: int) -> str:
    if d is None:
        return "-"
    return f"{d.mean:.{digits}f} ± {_num(d.sd, digits)}"


def _reduction_cell(c: Comparison | None) -> str:
    if c is None:
        return "-"
    return f"{_num(c.mean_pct, 1)} % [{_num(c.ci_pct[0], 1)}, {_num(c.ci_pct[1], 1)}], {T_TEST} {p_text(c.p_t_holm)} (Holm)"


def paper_table(g: GroupResult, outcome: str) -> list[str]:
    """The paper's layout for one outcome: a row per speed; mean ± SD across subjects per
    condition; the mean reduction of Assist On against each baseline with its CI and Holm-adjusted t-test."""
    conds = _conditions(g)
    desc = {(d.speed_mps, d.condition): d for d in g.descriptives if d.outcome == outcome}
    comp = {(c.speed_mps, c.baseline): c for c in g.comparisons if c.outcome == outcome and c.condition == ASSIST_ON}
    digits = _digits(outcome)
    lvl = f"{100 * g.ci_level:g} % CI"
    header = ["speed", "n"] + [f"{c}, mean ± SD" for c in conds] + [f"Assist On vs {b}: reduction, {lvl}" for b in BASELINES]
    rows = []
    for v in _speeds(g, outcome):
        n = max((desc[(v, c)].n for c in conds if (v, c) in desc), default=0)
        rows.append([_speed_label(v), n] + [_mean_sd(desc.get((v, c)), digits) for c in conds]
                    + [_reduction_cell(comp.get((v, b))) for b in BASELINES])  # fmt: skip
    return table(header, rows, right=[1])


def _markdown(g: GroupResult, path: Path, figs: list[Path], warns: list[str]) -> Path:
    lvl = f"{100 * g.ci_level:g} %"
    lines = [f"# Group outcomes: {len(g.wearers)} wearers", "", f"Wearers: {', '.join(g.wearers)}.", "", SIGN, "",
             f"Across subjects: each subject's mean over their trials; SD across subjects; {lvl} confidence intervals by"
             f" Student's t. Tests are two-sided, paired over the subjects with both conditions; Holm's correction runs within"
             f" one outcome family and one comparison, across speeds and muscles; significant at {g.alpha:g}.", ""]  # fmt: skip
    for o in _outcomes(g):
        lines += [f"## {title(o)}", ""] + paper_table(g, o) + [""]
    mech = mechanics_table(g)
    if mech:
        lines += ["## Exo mechanics (mean ± SD across subjects)", "", MECHANICS_NOTE, ""] + mech + [""]
    lines += ["## Every condition", ""]
    lines += table(["outcome", "speed", "condition", "n", "mean", "SD", f"{lvl} CI"],
                   [[title(d.outcome), _speed_label(d.speed_mps), d.condition, d.n, _num(d.mean, 3), _num(d.sd, 3),
                     f"[{_num(d.ci[0], 3)}, {_num(d.ci[1], 3)}]"] for d in g.descriptives], right=[3, 4, 5])  # fmt: skip
    lines += ["", "## Paired comparisons", ""]
    lines += table(["outcome", "speed", "comparison", "n", "reduction %, mean ± SD", f"{lvl} CI %", "mean difference", "d_z",
                    "p, test (Holm-adjusted)", "significant"],
                   [[title(c.outcome), _speed_label(c.speed_mps), f"{c.condition} vs {c.baseline}", c.n,
                     f"{_num(c.mean_pct, 1)} ± {_num(c.sd_pct, 1)}", f"[{_num(c.ci_pct[0], 1)}, {_num(c.ci_pct[1], 1)}]",
                     f"{_num(c.mean_diff, 3)} {c.unit}", _num(c.d_z, 2), _p(c), _significant(c, g.alpha)]
                    for c in g.comparisons], right=[3])  # fmt: skip
    subj = [c for c in g.comparisons if c.outcome in ("metabolic_rate", "heart_rate") and c.condition == ASSIST_ON]
    if subj:
        lines += ["", "## Each subject's reductions (%)", ""]
        head = ["wearer"] + [f"{title(c.outcome).split(' (')[0]}, {_speed_label(c.speed_mps)}, vs {c.baseline}" for c in subj]
        lines += table(head, [[w] + [_num(c.reduction_pct[w], 1) if w in c.reduction_pct else "-" for c in subj] for w in g.wearers])
    if warns:
        lines += ["", "## Warnings", ""] + [f"- {w}" for w in warns]
    if figs:
        lines += ["", "## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figs]
    path.write_text("\n".join(lines) + "\n")
    return path


MECHANICS_NOTE = (
    "Over each condition's steady window while the exo is worn: interaction torque tau_hat (peak: per gait cycle,"
    " averaged), interaction power tau_hat x hip velocity split into its positive and negative parts (W), the share"
    " of samples with assistance commanded, stride time and cadence from the exo's gait events."
)
MECHANICS_HEAD = {"exo_peak_torque": "peak torque Nm", "exo_mean_torque": "mean abs torque Nm", "exo_power_pos": "positive power W",
                  "exo_power_neg": "negative power W", "exo_assist_share": "assisted %", "stride_time": "stride time s",
                  "cadence": "cadence steps/min"}  # fmt: skip


def mechanics_table(g: GroupResult) -> list[str]:
    """A row per speed and worn condition, a column per mechanic (mean ± SD across subjects); [] without telemetry."""
    desc = {(d.outcome, d.speed_mps, d.condition): d for d in g.descriptives if d.outcome in MECHANICS}
    if not desc:
        return []
    cols = [o for o in MECHANICS_HEAD if any(k[0] == o for k in desc)]
    keys = sorted({(k[1], k[2]) for k in desc}, key=lambda k: (k[0] is None, k[0] or 0.0, ORDER.get(k[1], 9)))
    rows = [[_speed_label(v), c] + [_mean_sd(desc.get((o, v, c)), 2) for o in cols] for v, c in keys]
    return table(["speed", "condition"] + [MECHANICS_HEAD[o] for o in cols], rows)


def _significant(c: Comparison, alpha: float) -> str:
    t = not math.isnan(c.p_t_holm) and c.p_t_holm < alpha
    w = not math.isnan(c.p_wilcoxon_holm) and c.p_wilcoxon_holm < alpha
    said = [name for name, yes in ((T_TEST, t), (WILCOXON, w)) if yes]
    return ", ".join(said) if said else "no"


def _descriptives_csv(g: GroupResult, path: Path) -> Path:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["outcome", "unit", "speed_mps", "condition", "n", "mean", "sd", "ci_low", "ci_high", "ci_level"])
        for d in g.descriptives:
            w.writerow([d.outcome, d.unit, "" if d.speed_mps is None else d.speed_mps, d.condition, d.n, d.mean, d.sd, d.ci[0], d.ci[1],
                        g.ci_level])  # fmt: skip
    return path


COMPARISON_COLUMNS = ["outcome", "unit", "speed_mps", "condition", "baseline", "n", "reduction_pct_mean", "reduction_pct_sd",
                      "reduction_pct_ci_low", "reduction_pct_ci_high", "ci_level", "mean_difference", "d_z", "p_paired_t",
                      "p_paired_t_holm", "p_wilcoxon", "p_wilcoxon_holm"]  # fmt: skip


def _comparisons_csv(g: GroupResult, path: Path) -> Path:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COMPARISON_COLUMNS)
        for c in g.comparisons:
            w.writerow([c.outcome, c.unit, "" if c.speed_mps is None else c.speed_mps, c.condition, c.baseline, c.n, c.mean_pct, c.sd_pct,
                        c.ci_pct[0], c.ci_pct[1], g.ci_level, c.mean_diff, c.d_z, c.p_t, c.p_t_holm, c.p_wilcoxon,
                        c.p_wilcoxon_holm])  # fmt: skip
    return path


def _subject_csv(g: GroupResult, path: Path) -> Path:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["wearer", "outcome", "speed_mps", "condition", "baseline", "reduction_pct"])
        for c in g.comparisons:
            for who, pct in c.reduction_pct.items():
                w.writerow([who, c.outcome, "" if c.speed_mps is None else c.speed_mps, c.condition, c.baseline, pct])
    return path


# --- figures ---------------------------------------------------------------------------------
def group_figure(g: GroupResult, outcomes: list[str], path: Path | None) -> Any:
    """A row of panels per outcome, a panel per speed; the figure (saved to ``path`` and closed
    if given; returned open otherwise, for checking). None without any of ``outcomes``."""
    import matplotlib.pyplot as plt

    if not outcomes:
        return None
    speeds = _speeds(g)
    fig, axes = plt.subplots(len(outcomes), len(speeds), figsize=(max(6.0, 3.6 * len(speeds)), 3.4 * len(outcomes) + 0.4), squeeze=False)
    for i, o in enumerate(outcomes):
        for j, v in enumerate(speeds):
            _panel(axes[i][j], g, o, v, ylabel=title(o) if j == 0 else "")
    fig.suptitle(f"{len(g.wearers)} wearers: mean and SD across subjects (bars, whiskers), each subject (points joined)\n"
                 "reductions of Assist On: positive = lower than the baseline", fontsize=9)  # fmt: skip
    fig.tight_layout()
    if path is None:
        return fig
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _panel(ax: Any, g: GroupResult, outcome: str, speed: float | None, ylabel: str) -> None:
    conds = _conditions(g)
    desc = {d.condition: d for d in g.descriptives if d.outcome == outcome and d.speed_mps == speed}
    xs = [k for k, c in enumerate(conds) if c in desc]
    top = 0.0
    for k in xs:
        d = desc[conds[k]]
        sd = 0.0 if math.isnan(d.sd) else d.sd
        ax.bar(k, d.mean, 0.7, color=_colour(conds[k], k), alpha=0.55, edgecolor=_colour(conds[k], k))
        ax.errorbar(k, d.mean, yerr=sd, color="k", capsize=4, lw=1.2, zorder=3)
        top = max(top, d.mean + sd, max(d.values.values()))
    for who in g.wearers:  # each subject, joined across conditions
        pts = [(k + POINTS_DX, desc[conds[k]].values[who]) for k in xs if who in desc[conds[k]].values]
        if pts:
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "-o", color="0.25", lw=0.7, ms=3, alpha=0.7, zorder=4)
    lo = min(0.0, min((min(d.values.values()) for d in desc.values()), default=0.0))
    comps = [c for c in g.comparisons if c.outcome == outcome and c.speed_mps == speed and c.condition == ASSIST_ON]
    comps.sort(key=lambda c: BASELINES.index(c.baseline))
    for n, c in enumerate(comps):  # in the band above the data, one block per baseline
        ax.text(0.98, 0.98 - LABEL_BAND * n, f"reduction {_num(c.mean_pct, 1)} % vs {c.baseline}\n{T_TEST} {p_text(c.p_t_holm)} (Holm)",
                transform=ax.transAxes, ha="right", va="top", fontsize=6.5)  # fmt: skip
    data_frac = 0.95 - LABEL_BAND * len(comps)  # the axes' height the bars, whiskers and points may take
    ax.set_ylim(lo, lo + max(top - lo, 1e-9) / data_frac)
    ax.set_xticks(range(len(conds)), conds, fontsize=8)
    ax.set_title(_speed_label(speed), fontsize=9)
    if ylabel:
        ax.set_ylabel(ylabel, fontsize=8)


def mechanics_figure(curves: Curves, path: Path) -> Path | None:
    """Interaction torque and power over the gait cycle across subjects (mean, SD shaded); None without curves."""
    if not curves:
        return None
    speeds = sorted({k[0] for k in curves}, key=lambda v: (v is None, v or 0.0))
    conds = sorted({k[1] for k in curves}, key=lambda n: (ORDER.get(n, 9), n))
    columns: list[tuple[float | None, list[CycleLine]]] = []
    for v in speeds:
        lines: list[CycleLine] = []
        for k, c in enumerate(conds):
            per = list(curves.get((v, c), {}).values())
            if per:
                lines.append((f"{c} (n = {len(per)})", _colour(c, k), per[0][0], per))
        columns.append((v, lines))
    return draw_cycle_mechanics(columns, "what the exo did over the gait cycle, across subjects (mean, SD shaded)", path, sd=True)

"""``exo study report WEARER``: tables, the paper-style figures and a summary, from the recorded data.

Written into the output folder:

* ``summary.md``: the wearer, sources, each condition's steady-state values, the reductions
  against No Exo and Assist Off, the EMG alignment and every warning;
* ``conditions.csv``, ``reductions.csv``: the same as tables;
* ``metabolic_heart_rate.png``: bars (mean, SD whiskers) per condition and speed, as the
  paper's metabolic / heart-rate figure;
* ``emg_activation.png``: mean A_t per muscle, condition and speed;
* ``emg_cycle.png``: muscle excitation over the gait cycle, mean and shaded SD per
  condition (a row per muscle, a column per speed), as the paper's muscle figure;
* ``mechanics_cycle.png``: the exo's interaction torque and power over the gait cycle per
  worn condition (a column per speed);
* ``timeline.png``: P per breath and heart rate over the session, conditions shaded and the
  steady-state windows marked: what the averages are taken from.
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from pathlib import Path

import numpy as np

from exo_pbbo.study.analysis import BASELINES, ConditionResult, WearerAnalysis, grouped, recording_date, reductions
from exo_pbbo.study.emg import PHASES
from exo_pbbo.study.markdown import table

#: the sign convention of every reduction in the study's tables and figures, said once per report
SIGN_SHORT = "Reduction = positive: 100 (baseline - value) / baseline %, against the baseline at the same speed (-5 means 5 % higher)."

COLOURS = {"No Exo": "#7f7f7f", "Assist Off": "#1f77b4", "Assist On": "#d62728"}
ORDER = {"No Exo": 0, "Assist Off": 1, "Assist On": 2}
#: the fraction of a bar panel's height each line of reduction labels takes (above every bar and whisker)
LABEL_BAND = 0.12


def _colour(name: str, i: int) -> str:
    return COLOURS.get(name, f"C{(i + 3) % 10}")


def _speeds(results: list[ConditionResult]) -> list[float | None]:
    return sorted({r.condition.speed_mps for r in results}, key=lambda v: (v is None, v or 0.0))


def _names(results: list[ConditionResult]) -> list[str]:
    return sorted({r.condition.name for r in results}, key=lambda n: (ORDER.get(n, 9), n))


def _speed_label(v: float | None) -> str:
    return "overground" if v is None else f"{v:g} m/s"


def write_report(wa: WearerAnalysis, out: str | Path, progress: Callable[[int, int, str], None] | None = None) -> list[Path]:
    """Write the wearer's report into ``out``; returns the files written. ``progress(done,
    total, what)`` after each of its 8 files."""
    import matplotlib

    matplotlib.use("Agg")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    steps: list[tuple[str, Callable[[WearerAnalysis, Path], Path | None]]] = [
        ("conditions.csv", _conditions_csv), ("reductions.csv", _reductions_csv), ("metabolic_heart_rate.png", _bars_met_hr),
        ("emg_activation.png", _emg_bars), ("emg_cycle.png", _emg_cycle), ("mechanics_cycle.png", _mechanics_cycle),
        ("timeline.png", _timeline),
    ]  # fmt: skip
    made: list[Path | None] = []
    for i, (name, write) in enumerate(steps, start=1):
        made.append(write(wa, out / name))
        if progress is not None:
            progress(i, len(steps) + 1, name)
    files = [f for f in made if f is not None]
    files.append(_summary(wa, out / "summary.md", [f for f in files if f.suffix == ".png"]))
    if progress is not None:
        progress(len(steps) + 1, len(steps) + 1, "summary.md")
    return files


def _fmt(v: float | None, digits: int = 2) -> str:
    return "" if v is None else f"{v:.{digits}f}"


def _conditions_csv(wa: WearerAnalysis, path: Path) -> Path:
    muscles = sorted({m for r in wa.results for m in r.emg})
    head = ["wearer", "session", "speed_mps", "condition", "label", "start_utc_s", "duration_s", "metabolic_w_kg", "metabolic_sd",
            "breaths", "heart_rate_bpm", "heart_rate_sd", "beats_notified"]  # fmt: skip
    for m in muscles:
        head += [f"{m}_mean_at_uv", f"{m}_sd_uv", f"{m}_cycles", f"{m}_peak_uv", f"{m}_integral_uv_pct", f"{m}_cycles_from"]
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(head)
        for s in wa.sessions:
            for r in s.results:
                w.writerow([wa.wearer, s.name or s.recording.name] + _condition_row(r, muscles))
    return path


def _condition_row(r: ConditionResult, muscles: list[str]) -> list[object]:
    c = r.condition
    row: list[object] = [c.speed_mps, c.name, c.label, f"{c.start:.3f}", f"{c.duration_s:.1f}"]
    row += [_fmt(r.metabolic.mean, 4), _fmt(r.metabolic.sd, 4), r.metabolic.n] if r.metabolic else ["", "", ""]
    row += [_fmt(r.heart_rate.mean), _fmt(r.heart_rate.sd), r.heart_rate.n] if r.heart_rate else ["", "", ""]
    for m in muscles:
        e = r.emg.get(m)
        row += [_fmt(e.mean_at), _fmt(e.sd_at), e.cycles, _fmt(e.peak), _fmt(e.integral, 1), e.events] if e else [""] * 6
    return row


def _reductions_csv(wa: WearerAnalysis, path: Path) -> Path:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["wearer", "speed_mps", "measure", "condition", "baseline", "value", "baseline_value", "reduction_pct"])
        for red in reductions(wa.results):
            w.writerow([wa.wearer, red.speed_mps, red.measure, red.condition, red.baseline, f"{red.value:.4f}",
                        f"{red.baseline_value:.4f}", f"{red.pct:.2f}"])  # fmt: skip
    return path


def _bar_panel(ax, wa: WearerAnalysis, get, ylabel: str, title: str) -> bool:  # noqa: ANN001
    g = grouped(wa.results)
    speeds, names = _speeds(wa.results), _names(wa.results)
    width = 0.8 / max(1, len(names))
    drew = False
    top = 0.0
    for j, name in enumerate(names):
        xs, ms, sds = [], [], []
        for i, v in enumerate(speeds):
            vals = [s for s in (get(r) for r in g.get((v, name), [])) if s is not None]
            if not vals:
                continue
            xs.append(i + (j - (len(names) - 1) / 2) * width)
            ms.append(float(np.mean([s.mean for s in vals])))
            sds.append(float(np.mean([s.sd for s in vals])))
        if xs:
            drew = True
            ax.bar(xs, ms, width * 0.92, yerr=sds, capsize=3, color=_colour(name, j), label=name)
            top = max(top, max(m + sd for m, sd in zip(ms, sds)))
    rows = 0
    for red in reductions(wa.results):
        if red.measure.startswith(ylabel.split(" (")[0]) and red.condition == "Assist On" and red.speed_mps in speeds:
            k = BASELINES.index(red.baseline)
            rows = max(rows, k + 1)
            # in the band above every bar and whisker: x at the speed, y in the axes' height
            ax.text(speeds.index(red.speed_mps), 0.98 - LABEL_BAND * k, f"reduction {red.pct:.1f} %\nvs {red.baseline}", ha="center",
                    va="top", fontsize=6.5, transform=ax.get_xaxis_transform())  # fmt: skip
    ax.set_xticks(range(len(speeds)), [_speed_label(v) for v in speeds])
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.set_ylim(0.0, max(top, 1e-9) / (0.95 - LABEL_BAND * rows))
    if drew:
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=len(names), frameon=False)
    return drew


def _bars_met_hr(wa: WearerAnalysis, path: Path) -> Path | None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    a = _bar_panel(axes[0], wa, lambda r: r.metabolic, "metabolic rate (W/kg)", "(a) metabolic rate, last 3 min of each condition")
    b = _bar_panel(axes[1], wa, lambda r: r.heart_rate, "heart rate (bpm)", "(b) heart rate")
    if not (a or b):
        plt.close(fig)
        return None
    fig.suptitle(f"{wa.wearer}: mean and SD over the steady-state window")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _emg_bars(wa: WearerAnalysis, path: Path) -> Path | None:
    import matplotlib.pyplot as plt

    muscles = sorted({m for r in wa.results for m in r.emg})
    if not muscles:
        return None
    fig, axes = plt.subplots(1, len(muscles), figsize=(5.5 * len(muscles), 4.2), squeeze=False)
    for ax, m in zip(axes[0], muscles):
        _bar_panel(ax, wa, lambda r, m=m: _emg_stat(r, m), f"{m} mean A_t (uV)", f"{m}: muscle activation A_t ({wa.steady_s:.0f} s window)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _emg_stat(r: ConditionResult, m: str):  # noqa: ANN202 - a Stat-like (mean, sd)
    from exo_pbbo.study.metabolic import Stat

    e = r.emg.get(m)
    return None if e is None else Stat(e.mean_at, e.sd_at, max(e.cycles, 1))


def _emg_cycle(wa: WearerAnalysis, path: Path) -> Path | None:
    import matplotlib.pyplot as plt

    muscles = sorted({m for r in wa.results for m, e in r.emg.items() if e.mean_curve is not None})
    if not muscles:
        return None
    speeds = _speeds(wa.results)
    fig, axes = plt.subplots(len(muscles), len(speeds), figsize=(4.2 * len(speeds), 3.2 * len(muscles)), squeeze=False, sharex=True)
    g = grouped(wa.results)
    names = _names(wa.results)
    for i, m in enumerate(muscles):
        for j, v in enumerate(speeds):
            ax = axes[i][j]
            for k, name in enumerate(names):
                es = [r.emg[m] for r in g.get((v, name), []) if m in r.emg]
                curves = [(e.mean_curve, e.sd_curve) for e in es if e.mean_curve is not None and e.sd_curve is not None]
                if not curves:
                    continue
                mean = np.mean([c[0] for c in curves], axis=0)
                sd = np.mean([c[1] for c in curves], axis=0)
                n = sum(e.cycles for e in es)
                ax.plot(PHASES, mean, color=_colour(name, k), label=f"{name} ({n} cycles)")
                ax.fill_between(PHASES, mean - sd, mean + sd, color=_colour(name, k), alpha=0.2, linewidth=0)
            ax.set_title(f"{m} at {_speed_label(v)}", fontsize=10)
            ax.set_xlim(0, 100)
            if i == len(muscles) - 1:
                ax.set_xlabel("gait cycle (%), 0 = heel strike")
            if j == 0:
                ax.set_ylabel("excitation A_t (uV)")
            ax.legend(fontsize=7)
    fig.suptitle(f"{wa.wearer}: muscle excitation over the gait cycle\nmean (line) and SD (shade) over cycles", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# One line of draw_cycle_mechanics: (label, colour, gait phase in %, curves), the curves one
# (phase %, torque tau_hat in Nm, power tau_hat * qd in W) triple per condition run or subject.
CycleLine = tuple[str, str, np.ndarray, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]


def draw_cycle_mechanics(columns: list[tuple[float | None, list[CycleLine]]], title: str, path: Path, sd: bool) -> Path:
    """Interaction torque (top row) and power (bottom row) over the gait cycle, a column per
    speed, a line per condition: the mean over its curves, the SD shaded when ``sd`` and
    there are two or more. Torque > 0 flexes the hip; power > 0 is work done on the wearer."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(columns), figsize=(max(6.0, 4.4 * len(columns)), 6.4), squeeze=False, sharex=True)
    for j, (v, lines) in enumerate(columns):
        for label, colour, x, curves in lines:
            for row, idx, what in ((0, 1, "interaction torque tau_hat (Nm)"), (1, 2, "interaction power tau_hat x qd (W)")):
                y = np.array([c[idx] for c in curves])
                mean = np.nanmean(y, axis=0)
                ax = axes[row][j]
                ax.plot(x, mean, color=colour, label=label)
                if sd and len(y) > 1:
                    spread = np.nanstd(y, axis=0, ddof=1)
                    ax.fill_between(x, mean - spread, mean + spread, color=colour, alpha=0.2, linewidth=0)
                ax.axhline(0.0, color="0.6", lw=0.6)
                if j == 0:
                    ax.set_ylabel(what, fontsize=8)
        axes[0][j].set_title(_speed_label(v), fontsize=10)
        axes[1][j].set_xlabel("gait cycle (%), 0 = heel strike (left leg)")
        axes[0][j].set_xlim(0, 100)
        axes[0][j].legend(fontsize=7)
    fig.suptitle(f"{title}\n(torque > 0 flexes the hip; power > 0: work done on the wearer)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _mechanics_cycle(wa: WearerAnalysis, path: Path) -> Path | None:
    """Interaction torque and power of the left leg over the gait cycle, a line per worn condition, a column per speed."""
    with_curves = [r for r in wa.results if r.mechanics is not None and r.mechanics.curves is not None]
    if not with_curves:
        return None
    g = grouped(with_curves)
    columns: list[tuple[float | None, list[CycleLine]]] = []
    for v in _speeds(with_curves):
        lines: list[CycleLine] = []
        for k, name in enumerate(_names(with_curves)):
            curves = [r.mechanics.curves for r in g.get((v, name), []) if r.mechanics is not None and r.mechanics.curves is not None]
            if curves:
                lines.append((name, _colour(name, k), curves[0][0], curves))
        columns.append((v, lines))
    return draw_cycle_mechanics(columns, f"{wa.wearer}: what the exo did over the gait cycle, steady windows", path, sd=False)


def _timeline(wa: WearerAnalysis, path: Path) -> Path | None:
    import matplotlib.pyplot as plt

    sess = [s for s in wa.sessions if s.power is not None or s.heart_rate is not None]
    if not sess:
        return None
    fig, axes = plt.subplots(len(sess), 1, figsize=(12, 3.4 * len(sess)), squeeze=False)
    for ax, s in zip(axes[:, 0], sess):
        t0 = s.conditions[0].start
        for k, c in enumerate(s.conditions):
            ax.axvspan((c.start - t0) / 60, (c.end - t0) / 60, color=_colour(c.name, k), alpha=0.10)
            lo, hi = c.steady(wa.steady_s)
            ax.axvspan((lo - t0) / 60, (hi - t0) / 60, color=_colour(c.name, k), alpha=0.18)
            ax.text((c.start - t0) / 60, 1.0, f" {c.name}\n {_speed_label(c.speed_mps)}", transform=ax.get_xaxis_transform(),
                    va="top", fontsize=7)  # fmt: skip
        if s.power is not None:
            ax.plot((s.power[0] - t0) / 60, s.power[1], ".", ms=2, color="k", label="P per breath (W/kg)")
            ax.set_ylabel("metabolic rate (W/kg)")
        if s.heart_rate is not None:
            ax2 = ax.twinx()
            ax2.plot((s.heart_rate[0] - t0) / 60, s.heart_rate[1], color="#2ca02c", lw=0.8, label="heart rate (bpm)")
            ax2.set_ylabel("heart rate (bpm)", color="#2ca02c")
        ax.set_xlabel("minutes from the first condition's start")
        ax.set_title(f"{s.recording.name} ({recording_date(s)}): conditions shaded, the steady-state windows darker", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _mechanics_cells(r: ConditionResult) -> list[str]:
    m = r.mechanics
    assert m is not None
    return [_fmt(m.peak_torque), _fmt(m.mean_torque), _fmt(m.power_pos), _fmt(m.power_neg), _fmt(m.assist_share, 1),
            _fmt(m.stride_time, 3), _fmt(m.cadence, 1)]  # fmt: skip


def _summary(wa: WearerAnalysis, path: Path, figs: list[Path]) -> Path:
    lines = [f"# Outcomes of {wa.wearer}", "",
             f"Body mass {wa.body_mass_kg:g} kg; steady state = the last {wa.steady_s:.0f} s of each condition;"
             " metabolic rate P = (0.278 VO2 + 0.075 VCO2) / m (W/kg);"
             " muscle activation A_t = windowed RMS of the band-passed EMG.", ""]  # fmt: skip
    for s in wa.sessions:
        st = s.read
        how = "complete" if st.complete else ("cut off: read to its last complete chunk" if st.truncated else "not closed")
        lines.append(f"- recording `{s.recording}` ({recording_date(s)}, {st.messages} messages, {how}); {len(s.conditions)} conditions")
    muscles = sorted({m for r in wa.results for m in r.emg})
    rows = []
    for r in wa.results:
        c = r.condition
        met = f"{r.metabolic.mean:.2f} ± {r.metabolic.sd:.2f} ({r.metabolic.n} breaths)" if r.metabolic else "-"
        hr = f"{r.heart_rate.mean:.1f} ± {r.heart_rate.sd:.1f}" if r.heart_rate else "-"
        emg = [f"{r.emg[m].mean_at:.1f} ± {r.emg[m].sd_at:.1f}" + (f" ({r.emg[m].cycles} cycles)" if r.emg[m].cycles else "")
               if m in r.emg else "-" for m in muscles]  # fmt: skip
        rows.append([_speed_label(c.speed_mps), c.name + (f" ({c.label})" if c.label else ""), f"{c.duration_s:.0f}", met, hr] + emg)
    head = ["speed", "condition", "duration s", "metabolic W/kg", "heart rate bpm"] + [f"{m} A_t uV" for m in muscles]
    lines += [
        "",
        "## Steady state per condition",
        "",
        "Mean ± SD within the window: over its breaths, heart-rate notifications or gait"
        " cycles (one wearer; `exo study group` gives the SD across wearers).",
        "",
    ] + table(head, rows, right=[2])
    reds = reductions(wa.results)
    lines += ["", "## Reductions", "", f"{SIGN_SHORT}", ""]
    lines += table(["speed", "measure", "condition", "vs", "reduction %"],
                   [[_speed_label(r.speed_mps), r.measure, r.condition, r.baseline, f"{r.pct:.1f}"] for r in reds], right=[4])  # fmt: skip
    mech = [r for r in wa.results if r.mechanics is not None]
    if mech:
        head = ["speed", "condition", "peak torque Nm", "mean abs torque Nm", "positive power W", "negative power W", "assisted %",
                "stride time s", "cadence steps/min"]  # fmt: skip
        lines += [
            "",
            "## Exo mechanics",
            "",
            "Over each steady window: interaction torque tau_hat (peak per gait cycle, averaged),"
            " power tau_hat x hip velocity (positive and negative parts), share of samples assisted, stride time, cadence.",
            "",
        ]
        lines += table(
            head,
            [
                [_speed_label(r.condition.speed_mps), r.condition.name + (f" ({r.condition.label})" if r.condition.label else "")]
                + _mechanics_cells(r)
                for r in mech
            ],
        )
    for s in wa.sessions:
        if s.alignment is not None:
            lines += ["", f"## EMG alignment ({s.recording.name})", ""] + [f"- {x}" for x in s.alignment.lines()]
    warns = [w for s in wa.sessions for w in s.warnings]
    if warns:
        lines += ["", "## Warnings", ""] + [f"- {w}" for w in warns]
    lines += ["", "## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figs]
    path.write_text("\n".join(lines) + "\n")
    return path

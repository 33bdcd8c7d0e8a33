"""A study's outcomes as tidy tables: one long table (a row per wearer, session, condition,
speed, trial and outcome) and a wide one (a row per wearer), for R and pandas in one line::

    pandas.read_csv("long.csv")   /   pandas.read_parquet("long.parquet")   /   read.csv("wide.csv")

Outcomes (name, unit): ``metabolic_rate`` (W/kg, Brockway, steady window), ``heart_rate``
(bpm), per muscle ``emg_rms_<M>`` (uV, mean A_t), ``emg_peak_<M>`` (uV, peak of the mean
cycle envelope) and ``emg_integral_<M>`` (uV x % cycle). ``speed_mps`` is empty for
overground walking; ``trial`` numbers the repeats of one condition at one speed within a
session (1, 2, ...), in time order.
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from exo_pbbo.study.analysis import ConditionResult, WearerAnalysis

COLUMNS = ("wearer", "session", "condition", "speed_mps", "trial", "outcome", "value", "unit")
UNITS = {"metabolic_rate": "W/kg", "heart_rate": "bpm", "emg_rms": "uV", "emg_peak": "uV", "emg_integral": "uV %"}


@dataclass(frozen=True)
class Row:
    """One value of the long table."""

    wearer: str
    session: str  # the session's recording, as the study file names it
    condition: str
    speed_mps: float | None  # m/s; None: overground
    trial: int  # 1-based repeat of (condition, speed) within the session
    outcome: str
    value: float
    unit: str

    def as_list(self) -> list[object]:
        return [self.wearer, self.session, self.condition, "" if self.speed_mps is None else self.speed_mps, self.trial,
                self.outcome, repr(float(self.value)), self.unit]  # fmt: skip


def outcome_family(outcome: str) -> str:
    """``emg_rms_RF`` -> ``emg_rms``; metabolic_rate and heart_rate are their own family."""
    for fam in ("emg_rms", "emg_peak", "emg_integral"):
        if outcome.startswith(fam + "_"):
            return fam
    return outcome


def unit_of(outcome: str) -> str:
    from exo_pbbo.study.mechanics import UNITS as MECHANICS

    return UNITS.get(outcome_family(outcome)) or MECHANICS.get(outcome, "")


def outcome_values(r: ConditionResult) -> dict[str, float]:
    """Each outcome of one condition (outcome name -> value in its unit)."""
    d: dict[str, float] = {}
    if r.metabolic is not None:
        d["metabolic_rate"] = r.metabolic.mean
    if r.heart_rate is not None:
        d["heart_rate"] = r.heart_rate.mean
    for mu, e in sorted(r.emg.items()):
        d[f"emg_rms_{mu}"] = e.mean_at
        if e.peak is not None:
            d[f"emg_peak_{mu}"] = e.peak
        if e.integral is not None:
            d[f"emg_integral_{mu}"] = e.integral
    if r.mechanics is not None:
        d.update(r.mechanics.values())
    return d


def long_rows(wa: WearerAnalysis) -> list[Row]:
    """Every outcome of every condition of one wearer."""
    rows: list[Row] = []
    for s in wa.sessions:
        session = s.name or s.recording.name
        seen: dict[tuple[str, float | None], int] = {}
        for r in sorted(s.results, key=lambda r: r.condition.start):
            c = r.condition
            trial = seen.get((c.name, c.speed_mps), 0) + 1
            seen[(c.name, c.speed_mps)] = trial
            for k, v in outcome_values(r).items():
                if np.isfinite(v):
                    rows.append(Row(wa.wearer, session, c.name, c.speed_mps, trial, k, float(v), unit_of(k)))
    return rows


def subject_means(rows: list[Row]) -> dict[tuple[str, str, float | None, str], float]:
    """(wearer, outcome, speed, condition) -> the mean over that wearer's trials and sessions."""
    acc: dict[tuple[str, str, float | None, str], list[float]] = {}
    for r in rows:
        acc.setdefault((r.wearer, r.outcome, r.speed_mps, r.condition), []).append(r.value)
    return {k: float(np.mean(v)) for k, v in acc.items()}


def speed_text(v: float | None) -> str:
    return "overground" if v is None else f"{v:g}"


def write_long_csv(rows: list[Row], path: Path) -> Path:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow(r.as_list())
    return path


def write_long_parquet(rows: list[Row], path: Path) -> Path | None:
    """The long table as Parquet (pyarrow, as ``exo recording export`` uses); None without pyarrow."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    table = pa.table({
        "wearer": pa.array([r.wearer for r in rows], pa.string()),
        "session": pa.array([r.session for r in rows], pa.string()),
        "condition": pa.array([r.condition for r in rows], pa.string()),
        "speed_mps": pa.array([r.speed_mps for r in rows], pa.float64()),
        "trial": pa.array([r.trial for r in rows], pa.int32()),
        "outcome": pa.array([r.outcome for r in rows], pa.string()),
        "value": pa.array([r.value for r in rows], pa.float64()),
        "unit": pa.array([r.unit for r in rows], pa.string()),
    })  # fmt: skip
    pq.write_table(table, path)
    return path


def wide_columns(rows: list[Row]) -> list[tuple[str, float | None, str]]:
    """(outcome, speed, condition) in a stable order: outcome, then speed, then condition."""
    from exo_pbbo.study.report import ORDER

    keys = {(r.outcome, r.speed_mps, r.condition) for r in rows}
    return sorted(keys, key=lambda k: (k[0], k[1] is None, k[1] or 0.0, ORDER.get(k[2], 9), k[2]))


def wide_name(outcome: str, speed: float | None, condition: str) -> str:
    """A column name R and pandas take as it is: ``metabolic_rate__1.0__Assist_On``."""
    return f"{outcome}__{speed_text(speed)}__{condition.replace(' ', '_')}"


def write_wide_csv(rows: list[Row], path: Path) -> Path:
    """One row per wearer, one column per (outcome, speed, condition): the mean over trials."""
    means = subject_means(rows)
    cols = wide_columns(rows)
    wearers = sorted({r.wearer for r in rows})
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["wearer"] + [wide_name(*c) for c in cols])
        for who in wearers:
            vals = [means.get((who, o, v, c)) for o, v, c in cols]
            w.writerow([who] + ["" if x is None else repr(float(x)) for x in vals])
    return path


#: (speed m/s, condition) -> wearer -> the left leg's (phase %, tau_hat Nm, power W) over the gait cycle
Curves = dict[tuple[float | None, str], dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]]


def mechanics_curves(wa: WearerAnalysis, into: Curves) -> None:
    """Add the wearer's mechanics curves to ``into`` (the mean over their trials of a condition)."""
    acc: dict[tuple[float | None, str], list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    for r in wa.results:
        if r.mechanics is not None and r.mechanics.curves is not None:
            acc.setdefault((r.condition.speed_mps, r.condition.name), []).append(r.mechanics.curves)
    for key, cs in acc.items():
        into.setdefault(key, {})[wa.wearer] = (cs[0][0], np.nanmean([c[1] for c in cs], axis=0), np.nanmean([c[2] for c in cs], axis=0))


def study_rows(folder: str | Path, wearers: list[str] | None = None, progress: Callable[[int, int, str], None] | None = None,
               curves: Curves | None = None) -> tuple[list[Row], list[str]]:  # fmt: skip
    """The long table of every wearer of the study (or of ``wearers``), and every warning of their
    analyses, each naming its wearer; ``curves``, if given, receives their mechanics curves."""
    from exo_pbbo.study.analysis import analyse_wearer
    from exo_pbbo.study.manifest import chosen_wearers, load_manifest

    names = chosen_wearers(load_manifest(folder), folder, wearers)  # before any is analysed
    rows: list[Row] = []
    warns: list[str] = []
    for i, who in enumerate(names):
        wa = analyse_wearer(folder, who)
        rows += long_rows(wa)
        if curves is not None:
            mechanics_curves(wa, curves)
        warns += [f"{who}: {w}" for s in wa.sessions for w in s.warnings]
        if progress is not None:
            progress(i + 1, len(names), who)
    return rows, warns

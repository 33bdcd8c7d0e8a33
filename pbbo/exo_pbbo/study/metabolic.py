"""Metabolic rate from breath-by-breath exports of portable metabolic systems (e.g. COSMED K5).

The paper's instantaneous metabolic cost (W/kg)::

    P = (0.278 VO2 + 0.075 VCO2) / m        VO2, VCO2 in mL/min, m in kg

(Brockway's equation with mL/min: 16.58 W per mL/s of O2 is 0.276 W per mL/min), and the
steady state of a condition is the mean of P over the last 3 minutes of its 5 minutes
(:func:`steady_state`, ``steady_s``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from exo_pbbo.study.tables import InputError, Plausible, numbers, read_csv_columns, times

DEFAULT_COLUMNS = {"time": "t", "vo2": "VO2", "vco2": "VCO2"}
UNITS = {"mL/min": 1.0, "L/min": 1000.0}
#: breaths a file may hold: one a second for a day
MAX_BREATHS = 86_400
#: what one breath can show, mL/min: resting adults take in ~250, the fittest athletes 7000 at most
VO2 = Plausible("VO2", 0.0, 10_000.0, "mL/min")
VCO2 = Plausible("VCO2", 0.0, 10_000.0, "mL/min")


@dataclass
class Breaths:
    """Breath-by-breath gas exchange on the wall clock."""

    t_wall: np.ndarray  # s since the Unix epoch, each breath
    vo2: np.ndarray  # mL/min
    vco2: np.ndarray  # mL/min
    source: str


def metabolic_power(vo2_ml_min: np.ndarray | float, vco2_ml_min: np.ndarray | float, body_mass_kg: float) -> np.ndarray:
    """P in W/kg (the paper's equation) from VO2 and VCO2 in mL/min and body mass in kg."""
    if not body_mass_kg or not np.isfinite(body_mass_kg) or body_mass_kg <= 0:
        raise InputError(f"body mass must be a positive number of kg, got {body_mass_kg!r}")
    return (0.278 * np.asarray(vo2_ml_min, dtype=float) + 0.075 * np.asarray(vco2_ml_min, dtype=float)) / body_mass_kg


def load_breaths(path: str | Path, columns: dict[str, str] | None = None, start_wall: float | None = None,
                 units: str = "mL/min") -> Breaths:  # fmt: skip
    """Read a breath-by-breath CSV: ``columns`` maps ``time``, ``vo2`` and ``vco2`` to its column names.

    Times are ISO 8601 dates and times, or relative to the file's start (``start_wall``);
    ``units`` is ``mL/min`` (default) or ``L/min``.
    """
    path = Path(path)
    cmap = DEFAULT_COLUMNS | dict(columns or {})
    unknown = set(cmap) - set(DEFAULT_COLUMNS)
    if unknown:
        raise InputError(f"metabolic column map: unknown role {', '.join(sorted(unknown))} (roles: time, vo2, vco2)")
    if units not in UNITS:
        raise InputError(f"metabolic units must be mL/min or L/min, got {units!r}")
    hint = "map the columns with --metabolic-columns time=NAME,vo2=NAME,vco2=NAME"
    cols, _ = read_csv_columns(path, cmap, "Metabolic", hint, max_rows=MAX_BREATHS, numeric=frozenset({"vo2", "vco2"}))
    time_text = cols["time"]
    assert isinstance(time_text, list)
    t = times(time_text, path, cmap["time"], "Metabolic", start_wall)
    vo2 = numbers(cols["vo2"], path, cmap["vo2"], "Metabolic") * UNITS[units]
    vco2 = numbers(cols["vco2"], path, cmap["vco2"], "Metabolic") * UNITS[units]
    if len(t) < 10:
        raise InputError(f"metabolic file {path}: only {len(t)} breaths")
    med = float(np.median(vo2))
    if 0 <= med < 50:
        raise InputError(
            f"metabolic file {path}: median VO2 {med:.3g} is far below any walking in mL/min: is it L/min? (--metabolic-units L/min)"
        )
    VO2.check(vo2, f"metabolic file {path}: column {cmap['vo2']!r}")
    VCO2.check(vco2, f"metabolic file {path}: column {cmap['vco2']!r}")
    return Breaths(t, vo2, vco2, str(path))


@dataclass(frozen=True)
class Stat:
    """A mean with its spread over a window."""

    mean: float
    sd: float
    n: int  # values averaged (breaths, beats, cycles)


def steady_state(t: np.ndarray, values: np.ndarray, end: float, steady_s: float = 180.0, start: float | None = None) -> Stat | None:
    """Mean and SD of ``values`` over ``[end - steady_s, end]`` (not before ``start``); None if empty."""
    lo = end - steady_s if start is None else max(start, end - steady_s)
    sel = (t >= lo) & (t <= end)
    if not np.any(sel):
        return None
    v = values[sel]
    return Stat(float(np.mean(v)), float(np.std(v, ddof=1)) if v.size > 1 else 0.0, int(v.size))

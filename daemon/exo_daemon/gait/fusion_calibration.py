"""Calibrating the fused speed model (:mod:`exo_daemon.gait.speed_fusion`) for one wearer.

Rows ``cycle_time_s,speed_mps,range_rad,peak_flexion_velocity_rad_s,mean_rad,grade`` come
from a treadmill recording (``exo daemon calibrate --record --speed V [--grade G]``): one
row per cycle feature (:class:`~exo_daemon.gait.stride_kinematics.StrideFeatures`), two per
cycle and leg, at a known speed (m/s) and grade (rise / run, + uphill). The first two
columns are the speed model's pairs, so the same file fits ``A, B, K``
(:mod:`exo_daemon.gait.speed_calibration`) too.

:func:`fit_fusion`, from the rows on flat ground (``|grade| < 0.005``): the weights
``w0, wT, wR, wP`` by least squares of the speed on ``[1, A exp(K T) + B, range, peak
flexion velocity]``, the mean hip angle ``hip_flat_mean_rad`` and the range's line
``range = r0 + r1 v`` (``range_at_rest_rad``, ``range_per_mps_rad``); from the rows on a grade
(if any): the mean angle's rise per unit grade (``slope_mean_rad_per_grade``, least squares
through zero) and the flat model's over-reading per unit grade uphill and downhill
(``slope_speed_up``/``down``: ``v_flat / v - 1 = c |grade|`` by least squares through zero,
:func:`over_reading`), and the paper's model's, for the cadence and stride estimators
(``slope_cadence_up``/``down``). The mean angle's figures and the paper's over-reading are
also :func:`fit_slope`'s, which the calibration runs without ``--fusion``: a rise under
:data:`MIN_RAD_PER_GRADE` turns slopes off, one over :data:`MAX_RAD_PER_GRADE` is refused. Rows that are not
steady walking (a cycle more than ``STEADY`` from its speed and grade's median: getting up to
the belt's speed, stepping off, a stumble) are left out first, for the speed model's pairs
too. Refused, with the reason, with flat rows at fewer than three speeds or fewer rows than
eight per weight.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from exo_daemon.gait.cycle_detector import GaitDetector
from exo_daemon.gait.speed_calibration import CalibrationRefused, walk_problem
from exo_daemon.gait.stride_kinematics import StrideKinematics

if TYPE_CHECKING:
    from exo_daemon.settings import GaitSettings

HEADER = "cycle_time_s,speed_mps,range_rad,peak_flexion_velocity_rad_s,mean_rad,grade"
FLAT = 0.005  # |grade| below this is flat ground
STEADY = 0.10  # a row whose cycle is further than this from its speed and grade's median is not steady walking


def steady_rows(rows: Sequence[Row]) -> list[Row]:
    """The rows of steady walking: each (speed, grade)'s rows whose cycle time lies within
    ``STEADY`` of that group's median. A recording holds the strides of getting up to the
    belt's speed, of stepping off it, a stumble: not the wearer's walking at that speed."""
    groups: dict[tuple[float, float], list[Row]] = {}
    for r in rows:
        groups.setdefault((round(r[1], 3), round(r[5], 3)), []).append(r)
    out: list[Row] = []
    for g in groups.values():
        med = float(np.median([r[0] for r in g]))
        out += [r for r in g if abs(r[0] - med) <= STEADY * med]
    return out


Row = tuple[float, float, float, float, float, float]


def stride_rows(
    t: Sequence[float], q: Mapping[str, Sequence[float]], qd: Mapping[str, Sequence[float]], g: GaitSettings, speed: float, grade: float
) -> list[Row]:
    """The rows of a recording: times ``t`` (s, evenly spaced), each leg's angle ``q`` (rad)
    and velocity ``qd`` (rad/s), walked at ``speed`` (m/s) on ``grade``; cycles outside the
    plausible period or below the stride range are left out."""
    if len(t) < 2:
        return []
    dt = (t[-1] - t[0]) / (len(t) - 1)
    rows: list[Row] = []
    for leg in q:
        det = GaitDetector(g, dt)
        kin = StrideKinematics(g.hysteresis_rad, g.max_cycle_s)
        for ti, qi, qdi in zip(t, q[leg], qd[leg]):
            det.update(ti, qi)
            assert det.reference is not None
            f = kin.update(ti, qi, qdi, det.reference)
            if f is not None and g.min_cycle_s <= f.period_s <= g.max_cycle_s and f.range_rad >= g.min_stride_range_rad:
                rows.append((f.period_s, speed, f.range_rad, f.peak_flexion_velocity_rad_s, f.mean_rad, grade))
    return rows


def read_rows(text: str, where: str = "rows") -> list[Row]:
    """The six-column rows of ``text`` (a header and ``#`` comments allowed); two-column
    pairs are refused, naming the line: they lack the features."""
    rows: list[Row] = []
    for i, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#") or line.startswith("cycle_time_s"):
            continue
        cells = [c.strip() for c in line.split(",")]
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            raise CalibrationRefused(f"{where}:{i}: expected numbers ({HEADER}), got {line[:60]!r}") from None
        if len(vals) != 6:
            raise CalibrationRefused(
                f"{where}:{i}: the fused model needs six columns ({HEADER}), got {len(vals)}: record with `--record` again"
            )
        if not all(math.isfinite(v) for v in vals) or vals[0] <= 0 or vals[1] <= 0:
            raise CalibrationRefused(f"{where}:{i}: values must be finite, the cycle time and speed > 0, got {line[:60]!r}")
        if why := walk_problem(vals[0], vals[1]):
            raise CalibrationRefused(f"{where}:{i}: {why}, got {line[:60]!r}")
        rows.append((vals[0], vals[1], vals[2], vals[3], vals[4], vals[5]))
    return rows


def flat_pairs(rows: Sequence[Row]) -> list[tuple[float, float]]:
    """The speed model's ``(cycle time s, speed m/s)`` pairs of the steady flat-ground rows."""
    return [(r[0], r[1]) for r in steady_rows(rows) if abs(r[5]) < FLAT]


@dataclass(frozen=True)
class SlopeFit:
    """What the rows say about the grade, for every estimator (:mod:`exo_daemon.gait.slope`)."""

    hip_flat_mean_rad: float  # rad, the flat rows' mean hip angle
    mean_rad_per_grade: float | None  # rad per unit grade; None: no rows on a grade; 0: too little to see a slope
    seen_rad_per_grade: float | None  # what the rows showed, before a rise too small to use became 0
    cadence: tuple[float | None, float | None]  # the paper's model's over-reading per unit grade (up, down)
    n_slope: int

    def keys(self) -> dict[str, float | bool]:
        """The ``gait:`` keys this fit sets."""
        out: dict[str, float | bool] = {"hip_flat_mean_rad": self.hip_flat_mean_rad}
        if self.mean_rad_per_grade is not None:
            out["slope_mean_rad_per_grade"] = self.mean_rad_per_grade
        up, down = self.cadence
        if up is not None:
            out["slope_cadence_up"] = up
        if down is not None:
            out["slope_cadence_down"] = down
        return out


@dataclass(frozen=True)
class FusionFit:
    weights: tuple[float, float, float, float]  # w0 m/s, wT, wR m/s/rad, wP m/rad
    slope: SlopeFit
    slope_speed_up: float | None  # the fused flat model's over-reading per unit grade
    slope_speed_down: float | None
    range_line: tuple[float, float]  # (r0 rad, r1 rad per m/s): range = r0 + r1 v on flat ground
    n_flat: int
    n_dropped: int  # rows not of steady walking (:func:`steady_rows`)
    rmse_mps: float  # flat rows, one row's model against the treadmill's speed
    rmse_cadence_mps: float  # the same rows by the paper's model alone

    def keys(self) -> dict[str, float | bool]:
        """The ``gait:`` keys this fit sets."""
        w0, wt, wr, wp = self.weights
        out: dict[str, float | bool] = {
            "fusion_bias_mps": w0,
            "fusion_cadence": wt,
            "fusion_range_mps_rad": wr,
            "fusion_swing_m_rad": wp,
            "range_at_rest_rad": self.range_line[0],
            "range_per_mps_rad": self.range_line[1],
        }
        out |= self.slope.keys()
        if self.slope_speed_up is not None:
            out["slope_speed_up"] = self.slope_speed_up
        if self.slope_speed_down is not None:
            out["slope_speed_down"] = self.slope_speed_down
        return out


#: rad per unit grade: a mean hip angle that moves less than this with the grade cannot tell a
#: slope from the stride-to-stride spread (0.007-0.010 rad a cycle): 0.01 rad is 5 % of grade
MIN_RAD_PER_GRADE = 0.2
#: rad per unit grade: more is no hip's (a 10 % grade would flex it by half a radian)
MAX_RAD_PER_GRADE = 5.0


def over_reading(v_model: np.ndarray, v_true: np.ndarray, grade: np.ndarray) -> tuple[float | None, float | None]:
    """A flat-ground model's fractional over-reading per unit grade ``c`` in ``v_model / v_true
    - 1 = c |grade|``, by least squares through zero, uphill and downhill (None where no row is)."""
    over = v_model / v_true - 1.0

    def side(m: np.ndarray) -> float | None:
        g = np.abs(grade[m])
        return float(np.dot(over[m], g) / np.dot(g, g)) if len(g) else None

    return side(grade > 0), side(grade < 0)


def _arrays(rows: Sequence[Row]) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(steady rows, their flat ones, their graded ones, rows left out as not steady)."""
    kept = steady_rows(rows)
    arr = np.array(kept, dtype=float).reshape(-1, 6)
    return arr, arr[np.abs(arr[:, 5]) < FLAT], arr[np.abs(arr[:, 5]) >= FLAT], len(rows) - len(kept)


def fit_slope(rows: Sequence[Row], a: float, b: float, k: float) -> SlopeFit:
    """The flat-ground mean hip angle, its rise per unit grade (least squares through zero) and
    the paper's model ``a, b, k``'s over-reading per unit grade, from the steady rows."""
    _, flat, sl, _ = _arrays(rows)
    return _fit_slope(flat, sl, a, b, k)


def _fit_slope(flat: np.ndarray, sl: np.ndarray, a: float, b: float, k: float) -> SlopeFit:
    """:func:`fit_slope` on the steady rows already split into flat (``flat``) and graded (``sl``)."""
    if not len(flat):
        raise CalibrationRefused("no flat-ground rows (|grade| < 0.005): the flat mean hip angle needs some")
    m0 = float(np.mean(flat[:, 4]))
    if not len(sl):
        return SlopeFit(m0, None, None, (None, None), 0)
    gr = sl[:, 5]
    seen = float(np.dot(sl[:, 4] - m0, gr) / np.dot(gr, gr))
    if not abs(seen) <= MAX_RAD_PER_GRADE:
        raise CalibrationRefused(
            f"the mean hip angle moves {seen:+.3g} rad per unit grade, beyond the {MAX_RAD_PER_GRADE:g} a hip can:"
            " check the --grade of the graded recordings (rise / run: 0.05 for 5 %)"
        )
    per_grade = seen if abs(seen) >= MIN_RAD_PER_GRADE else 0.0
    return SlopeFit(m0, per_grade, seen, over_reading(a * np.exp(k * sl[:, 0]) + b, sl[:, 1], gr), len(sl))


def report_slope(f: SlopeFit) -> str:
    """The slope's fit in words."""

    def shown(x: float | None) -> str:
        return "-" if x is None else f"{x:.3f}"

    line = f"  flat-ground mean hip angle {f.hip_flat_mean_rad:.4f} rad"
    if f.mean_rad_per_grade is None:
        return line + "; no rows on a grade: the slope's figures stay as configured (record with --grade to fit them)"
    if f.mean_rad_per_grade == 0.0:
        return (
            line + f"; the mean hip angle moves {shown(f.seen_rad_per_grade)} rad per unit grade, less than"
            f" {MIN_RAD_PER_GRADE:g}: too little to tell a slope, so slopes are not corrected (slope_mean_rad_per_grade: 0)"
        )
    return (
        line + f"; it rises {f.mean_rad_per_grade:+.3f} rad per unit grade;"
        f" the paper's model over-reads {shown(f.cadence[0])} (up), {shown(f.cadence[1])} (down) per unit grade"
    )


def fit_fusion(rows: Sequence[Row], a: float, b: float, k: float) -> FusionFit:
    """The fused model's weights and slope figures from ``rows`` with the speed model ``a, b, k``."""
    _, flat, sl, dropped = _arrays(rows)
    speeds = sorted({round(float(v), 3) for v in flat[:, 1]})
    if len(speeds) < 3:
        raise CalibrationRefused(f"the fused model needs flat-ground rows at three or more speeds, got {len(speeds)}")
    if len(flat) < 32:
        raise CalibrationRefused(f"{len(flat)} flat-ground rows for 4 weights: record more strides (at least 32 rows)")
    v_t = a * np.exp(k * flat[:, 0]) + b
    x = np.column_stack([np.ones(len(flat)), v_t, flat[:, 2], flat[:, 3]])
    w, *_ = np.linalg.lstsq(x, flat[:, 1], rcond=None)
    res = x @ w - flat[:, 1]
    r1, r0 = np.polyfit(flat[:, 1], flat[:, 2], 1)
    up = down = None
    if len(sl):
        v_flat = w[0] + w[1] * (a * np.exp(k * sl[:, 0]) + b) + w[2] * sl[:, 2] + w[3] * sl[:, 3]
        up, down = over_reading(v_flat, sl[:, 1], sl[:, 5])
    return FusionFit(
        (float(w[0]), float(w[1]), float(w[2]), float(w[3])),
        _fit_slope(flat, sl, a, b, k),
        up,
        down,
        (float(r0), float(r1)),
        len(flat),
        dropped,
        float(np.sqrt(np.mean(res**2))),
        float(np.sqrt(np.mean((v_t - flat[:, 1]) ** 2))),
    )


def report_fusion(f: FusionFit) -> str:
    """The fit in words."""
    w0, wt, wr, wp = f.weights
    up = "-" if f.slope_speed_up is None else f"{f.slope_speed_up:.3f}"
    down = "-" if f.slope_speed_down is None else f"{f.slope_speed_down:.3f}"
    lines = [
        f"fused speed model from {f.n_flat} flat-ground rows and {f.slope.n_slope} on a grade"
        f" ({f.n_dropped} rows left out: their cycle was more than {STEADY:.0%} from their speed's median):",
        f"  v_flat = {w0:+.4f} + {wt:.4f} (A exp(K T) + B) + {wr:+.4f} range + {wp:+.4f} peak flexion velocity",
        f"  one cycle's RMSE {f.rmse_mps:.4f} m/s (the paper's model alone {f.rmse_cadence_mps:.4f} m/s)",
        f"  hip range {f.range_line[0]:.4f} + {f.range_line[1]:.4f} v rad",
        report_slope(f.slope),
    ]
    if f.slope.n_slope:
        lines.append(f"  the fused flat model over-reads {up} (up), {down} (down) per unit grade")
    return "\n".join(lines)

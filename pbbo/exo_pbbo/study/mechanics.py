"""What the exo did in a condition, from the recording's telemetry and gait events.

Per leg, over a condition's steady window (then averaged over the two legs):

* ``peak_torque``: Nm, the mean over gait cycles of each cycle's largest |tau_hat| (the
  interaction torque the NDOB estimates);
* ``mean_torque``: Nm, the mean |tau_hat| over the window;
* ``power_pos`` / ``power_neg``: W, the mean over the window of the positive and of the
  negative part of the interaction power ``P = tau_hat * qd`` (Nm x rad/s; positive when
  the exo's torque and the hip's motion agree: work done on the wearer; negative: the exo
  brakes the hip); ``power_neg`` is negative or zero;
* ``assist_share``: %, the share of the window's samples in which the commanded torque
  ``|tau_d|`` exceeds ``assist_threshold_nm`` (the assistance is on);

and from the left leg's gait events: ``stride_time`` (s, mean interval between events,
intervals outside 0.4-2.5 s dropped) and ``cadence`` (steps/min, two steps a stride:
``120 / stride_time``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: s, the stride intervals taken (a stop or a missed event falls outside)
STRIDE_S = (0.4, 2.5)
#: Nm, |tau_d| above which a sample counts as assisted (the study's ``assist_threshold_nm``)
ASSIST_THRESHOLD_NM = 0.5


@dataclass(frozen=True)
class LegSamples:
    """One leg's telemetry on the wall clock."""

    t: np.ndarray  # s since the Unix epoch
    tau_hat: np.ndarray  # Nm
    qd: np.ndarray  # rad/s (nan where the daemon sent none)
    tau_d: np.ndarray  # Nm


@dataclass(frozen=True)
class Mechanics:
    """A condition's exo mechanics (see the module's docstring); None where not measurable."""

    peak_torque: float | None  # Nm
    mean_torque: float | None  # Nm
    power_pos: float | None  # W
    power_neg: float | None  # W
    assist_share: float | None  # %
    stride_time: float | None  # s
    cadence: float | None  # steps/min
    samples: int
    #: the left leg over the gait cycle: (phase %, bin centres; mean tau_hat Nm; mean power W), or None
    curves: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def values(self) -> dict[str, float]:
        """Outcome name -> value, the measurable ones."""
        d = {"exo_peak_torque": self.peak_torque, "exo_mean_torque": self.mean_torque, "exo_power_pos": self.power_pos,
             "exo_power_neg": self.power_neg, "exo_assist_share": self.assist_share, "stride_time": self.stride_time,
             "cadence": self.cadence}  # fmt: skip
        return {k: float(v) for k, v in d.items() if v is not None and np.isfinite(v)}


UNITS = {"exo_peak_torque": "Nm", "exo_mean_torque": "Nm", "exo_power_pos": "W", "exo_power_neg": "W", "exo_assist_share": "%",
         "stride_time": "s", "cadence": "steps/min"}  # fmt: skip


#: %, the width of the gait-phase bins of the mechanics curves
PHASE_BIN_PCT = 2.0


def phase_curves(phase: np.ndarray, tau: np.ndarray, qd: np.ndarray,
                 bin_pct: float = PHASE_BIN_PCT) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:  # fmt: skip
    """Mean interaction torque (Nm) and power ``tau * qd`` (W) per gait-phase bin (phase in %,
    0 = heel strike); None with fewer than 10 samples that have a phase. Empty bins are nan."""
    ok = np.isfinite(phase) & np.isfinite(tau)
    if np.count_nonzero(ok) < 10:
        return None
    edges = np.arange(0.0, 100.0 + bin_pct, bin_pct)
    idx = np.clip(np.digitize(phase[ok] % 100.0, edges) - 1, 0, len(edges) - 2)
    n = np.bincount(idx, minlength=len(edges) - 1).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        t_mean = np.bincount(idx, weights=tau[ok], minlength=len(edges) - 1) / n
        p = tau[ok] * np.nan_to_num(qd[ok])
        p_mean = np.bincount(idx, weights=p, minlength=len(edges) - 1) / n
    return (edges[:-1] + bin_pct / 2, t_mean, p_mean)


def stride_times(events: np.ndarray) -> np.ndarray:
    """s, the intervals between consecutive events of one leg that a stride can last."""
    d = np.diff(np.sort(events))
    return d[(d >= STRIDE_S[0]) & (d <= STRIDE_S[1])]


def _leg(s: LegSamples, window: tuple[float, float], events: np.ndarray, threshold_nm: float) -> dict[str, float] | None:
    sel = (s.t >= window[0]) & (s.t <= window[1])
    if np.count_nonzero(sel) < 10:
        return None
    t, tau, qd, tau_d = s.t[sel], s.tau_hat[sel], s.qd[sel], s.tau_d[sel]
    out = {"mean_torque": float(np.mean(np.abs(tau))), "assist_share": 100.0 * float(np.mean(np.abs(tau_d) > threshold_nm))}
    ev = np.sort(events[(events >= window[0]) & (events <= window[1])])
    peaks = [float(np.max(np.abs(tau[(t >= a) & (t < b)]))) for a, b in zip(ev[:-1], ev[1:])
             if STRIDE_S[0] <= b - a <= STRIDE_S[1] and np.any((t >= a) & (t < b))]  # fmt: skip
    out["peak_torque"] = float(np.mean(peaks)) if peaks else float(np.max(np.abs(tau)))
    ok = np.isfinite(qd)
    if np.count_nonzero(ok) >= 10:
        p = tau[ok] * qd[ok]
        out["power_pos"] = float(np.mean(np.clip(p, 0.0, None)))
        out["power_neg"] = float(np.mean(np.clip(p, None, 0.0)))
    return out


def condition_mechanics(legs: dict[str, LegSamples], events: dict[str, np.ndarray], window: tuple[float, float],
                        threshold_nm: float = ASSIST_THRESHOLD_NM, phase: np.ndarray | None = None) -> Mechanics | None:  # fmt: skip
    """The mechanics over ``window`` (s since the Unix epoch) from each leg's samples and gait
    events (``events[leg]``, s); None without telemetry there (No Exo). ``phase``: %, the
    left leg's gait phase at each of its samples (for the curves)."""
    per = [r for leg, s in legs.items() if (r := _leg(s, window, events.get(leg, np.zeros(0)), threshold_nm)) is not None]
    if not per:
        return None

    def avg(key: str) -> float | None:
        vals = [r[key] for r in per if key in r]
        return float(np.mean(vals)) if vals else None

    left = events.get("left", np.zeros(0))
    st = stride_times(left[(left >= window[0]) & (left <= window[1])])
    stride = float(np.mean(st)) if len(st) else None
    n = int(sum(np.count_nonzero((s.t >= window[0]) & (s.t <= window[1])) for s in legs.values()))
    curves = None
    if phase is not None and "left" in legs:
        lg = legs["left"]
        sel = (lg.t >= window[0]) & (lg.t <= window[1])
        curves = phase_curves(phase[sel], lg.tau_hat[sel], lg.qd[sel])
    return Mechanics(avg("peak_torque"), avg("mean_torque"), avg("power_pos"), avg("power_neg"), avg("assist_share"), stride,
                     None if stride is None else 120.0 / stride, n, curves)  # fmt: skip

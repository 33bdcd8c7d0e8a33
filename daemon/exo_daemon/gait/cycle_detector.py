"""Gait-cycle detection, gait phase and walking speed (paper eq. 24), pure maths and a small state machine.

A cycle event is the joint angle crossing its reference angle *downwards* (hip
extension passing the mean angle, ~25 % of the cycle after heel strike for a normal
hip trajectory: ``event_phase_pct``), with hysteresis: the detector re-arms only after
the angle has been ``hysteresis_rad`` above the reference. The reference is a running
mean of the angle (time constant ``reference_time_constant_s``), so the detector needs no
calibration of the wearer's posture. The cycle time ``T_cycle`` is the time between two
events; implausible cycles (outside [min, max]) are dropped. Speed is
``v = A exp(K T) + B`` on the mean of the last ``average_cycles`` cycle times; a cycle
that differs from that mean by more than ``change_threshold_pct`` restarts the average,
so a change of pace is followed at the first stride of the new pace while steady
walking is averaged over several strides. While the average is refilling after a restart,
a cycle more than half that threshold from the previous one restarts it again: the first
cycle after a change straddles both paces and must not be averaged with the new one.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numpy as np
from scipy.optimize import curve_fit


def speed_from_cycle(cycle_time_s: float, a: float, b: float, k: float) -> float:
    """``v = A exp(K T) + B`` in m/s."""
    return a * math.exp(k * cycle_time_s) + b


def cycle_from_speed(speed_mps: float, a: float, b: float, k: float) -> float:
    """Inverse of :func:`speed_from_cycle` (s); needs ``(v - B) / A > 0``."""
    r = (speed_mps - b) / a
    if r <= 0:
        raise ValueError(f"speed {speed_mps} m/s is below the model's asymptote B = {b} m/s")
    return math.log(r) / k


def fit_speed_model(cycle_times: Sequence[float], speeds: Sequence[float]) -> tuple[float, float, float]:
    """Least-squares fit of ``(A, B, K)`` to (T, v) pairs (scipy); starts at the paper's values."""
    t = np.asarray(cycle_times, dtype=float)
    v = np.asarray(speeds, dtype=float)
    if t.shape != v.shape or t.size < 3:
        raise ValueError("need at least 3 (cycle time, speed) pairs of equal length")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v)) and np.all(t > 0)):
        raise ValueError("cycle times must be positive and all values finite")

    def model(tt, a, b, k):
        return a * np.exp(k * tt) + b

    (a, b, k), _ = curve_fit(model, t, v, p0=(7.2, 0.2, -2.0), maxfev=20000)
    return float(a), float(b), float(k)


class GaitDetector:
    """Per-leg detector; feed it ``(t, q)`` every tick."""

    def __init__(self, settings, dt: float) -> None:
        self.s = settings
        self.alpha = 1.0 - math.exp(-dt / settings.reference_time_constant_s)
        self.reference: float | None = None
        self.armed = False
        self.last_event: float | None = None
        self.cycles: deque[float] = deque(maxlen=settings.average_cycles)
        self.n_cycles = 0

    def update(self, t: float, q: float) -> bool:
        """Process one sample; True when a new cycle was completed at this sample."""
        if self.reference is None:
            self.reference = q
        self.reference += self.alpha * (q - self.reference)
        ref, h = self.reference, self.s.hysteresis_rad
        if q > ref + h:
            self.armed = True
        if self.armed and q < ref:
            self.armed = False
            done = False
            if self.last_event is not None:
                period = t - self.last_event
                if self.s.min_cycle_s <= period <= self.s.max_cycle_s:
                    mean = self.cycle_time
                    thr = self.s.change_threshold_pct / 100.0
                    if mean is not None and abs(period - mean) > thr * mean:
                        self.cycles.clear()  # a change of pace: follow it at once, do not average it away
                    elif (
                        self.cycles
                        and len(self.cycles) < (self.cycles.maxlen or 0)
                        and abs(period - self.cycles[-1]) > thr / 2 * self.cycles[-1]
                    ):
                        # Still settling after a change: the first cycle after it straddles both paces.
                        self.cycles.clear()
                    self.cycles.append(period)
                    self.n_cycles += 1
                    done = True
            self.last_event = t
            return done
        return False

    def forget(self) -> None:
        """Drop the cycle times (the wearer stopped): the next walk's speed starts afresh."""
        self.cycles.clear()

    @property
    def cycle_time(self) -> float | None:
        """Mean of the last ``average_cycles`` cycle times (s), None before the first."""
        return sum(self.cycles) / len(self.cycles) if self.cycles else None

    @property
    def last_cycle_time(self) -> float | None:
        return self.cycles[-1] if self.cycles else None

    def phase(self, t: float) -> float | None:
        """Gait phase (%) now, or None while no cycle is known or the wearer has stopped."""
        if self.last_event is None or not self.cycles:
            return None
        elapsed = t - self.last_event
        if elapsed > self.s.max_cycle_s:
            return None  # standing still: no phase, no assistance
        frac = min(elapsed / self.cycles[-1], 0.999)
        return (self.s.event_phase_pct + 100.0 * frac) % 100.0

    def speed(self) -> float | None:
        ct = self.cycle_time
        if ct is None:
            return None
        return speed_from_cycle(ct, self.s.speed_a, self.s.speed_b, self.s.speed_k)

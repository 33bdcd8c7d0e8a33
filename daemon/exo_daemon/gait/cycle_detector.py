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
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from exo_daemon.settings import GaitSettings


def speed_from_cycle(cycle_time_s: float, a: float, b: float, k: float) -> float:
    """``v = A exp(K T) + B`` in m/s."""
    return a * math.exp(k * cycle_time_s) + b


def cycle_from_speed(speed_mps: float, a: float, b: float, k: float) -> float:
    """Inverse of :func:`speed_from_cycle` (s); needs ``(v - B) / A > 0``."""
    r = (speed_mps - b) / a
    if r <= 0:
        raise ValueError(f"speed {speed_mps} m/s is below the model's asymptote B = {b} m/s")
    return math.log(r) / k


class SpeedFitRefused(ValueError):
    """The (T, v) pairs cannot give ``v = A exp(K T) + B``; ``str()`` says why."""


# The search for K runs over kappa = K * (T_max - T_min), the curve's bend across the data: the
# residual's minimum lies within a few units of 0 for walking data; |kappa| = 60 is an exponential
# that rises by e^60 across the pairs, a step rather than a curve.
_KAPPA_MAX = 60.0
_KAPPA_STEP = 0.25
_INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0


class _SeparableFit:
    """For a fixed K, ``v = A exp(K T) + B`` is linear in A and B: their least squares in closed form.

    With ``tau = T - mean(T)`` and the basis ``e(K) = (exp(K tau) - 1) / K`` (``= tau`` at K = 0,
    continuous in K), the model is ``v = B' + c e(K)``, so that
    ``c = sum (e - mean e)(v - mean v) / sum (e - mean e)^2``, ``B' = mean v - c mean e``, and
    ``A = (c / K) exp(-K mean(T))``, ``B = B' - c / K``. ``S(K)`` is the sum of squared residuals.
    """

    def __init__(self, t: np.ndarray, v: np.ndarray) -> None:
        self.t_mean = float(np.mean(t))
        self.tau = t - self.t_mean
        self.v = v

    def basis(self, k: float) -> np.ndarray:
        return self.tau.copy() if k == 0.0 else np.asarray(np.expm1(k * self.tau) / k)

    def solve(self, k: float) -> tuple[float, float, np.ndarray]:
        """``(c, B', residuals v - B' - c e)`` at ``k`` (1/s)."""
        e = self.basis(k)
        de, dv = e - e.mean(), self.v - self.v.mean()
        c = float(np.dot(de, dv) / np.dot(de, de))
        b_prime = float(self.v.mean() - c * e.mean())
        return c, b_prime, self.v - b_prime - c * e

    def sse(self, k: float) -> float:
        r = self.solve(k)[2]
        return float(np.dot(r, r))

    def stationarity(self, k: float) -> float:
        """``sum r tau exp(K tau)``: zero where dS/dK is (``dS/dK = -2 (c / K)`` times it)."""
        r = self.solve(k)[2]
        return float(np.dot(r, self.tau * np.exp(k * self.tau)))


def _golden_section(f: Callable[[float], float], lo: float, hi: float, tol: float) -> tuple[float, float, float]:
    """Narrow ``[lo, hi]`` around a minimum of a unimodal ``f`` to width ``tol``, each step keeping
    the ``1/phi = 0.618`` of the interval that holds the smaller of the two inner values.
    Returns ``(best x, lo, hi)``."""
    x1, x2 = hi - _INV_PHI * (hi - lo), lo + _INV_PHI * (hi - lo)
    f1, f2 = f(x1), f(x2)
    while hi - lo > tol:
        if f1 <= f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - _INV_PHI * (hi - lo)
            f1 = f(x1)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + _INV_PHI * (hi - lo)
            f2 = f(x2)
    return (x1 if f1 <= f2 else x2), lo, hi


def _secant_root(h: Callable[[float], float], x0: float, x1: float, within: tuple[float, float], steps: int = 8) -> float:
    """A root of ``h`` by secant steps ``x <- x1 - h(x1) (x1 - x0) / (h(x1) - h(x0))`` from ``x0, x1``,
    stopping at rounding or before a step would leave ``within``."""
    h0, h1 = h(x0), h(x1)
    for _ in range(steps):
        if h1 == h0:
            break
        x2 = x1 - h1 * (x1 - x0) / (h1 - h0)
        if not within[0] <= x2 <= within[1]:
            break
        x0, h0, x1, h1 = x1, h1, x2, h(x2)
        if abs(x1 - x0) <= 4 * np.finfo(float).eps * abs(x1):
            break
    return x1


def fit_speed_model(cycle_times: Sequence[float] | np.ndarray, speeds: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    """Least-squares ``(A, B, K)`` of ``v = A exp(K T) + B`` (m/s, m/s, 1/s) to (T s, v m/s) pairs.

    Minimises ``sum (A exp(K T_i) + B - v_i)^2``. For each K, A and B have a closed form
    (:class:`_SeparableFit`), which leaves a one-dimensional ``S(K)``: scanned on a grid of
    ``K (T_max - T_min)`` in [-60, 60] (steps of 0.25) to bracket its least value, narrowed by
    golden-section search, then the root of ``dS/dK`` polished by secant steps within the
    bracket (kept if closer to zero than golden section's). No starting guess is needed.

    Raises :class:`SpeedFitRefused` (a ``ValueError``) for fewer than three pairs, non-finite
    values, cycle times that are not > 0 or have fewer than three distinct values, a least
    residual at the edge of the scan (the pairs do not follow an exponential: did not converge),
    and a fit whose three parameters the pairs do not determine: K = 0 (a straight line), or
    the Jacobian ``[exp(K tau), 1, A' tau exp(K tau)]`` (``tau = T - mean T``,
    ``A' = A exp(K mean T)``), columns scaled to unit length, with a singular value below
    ``sqrt(eps)`` of the largest.
    """
    t = np.asarray(cycle_times, dtype=float)
    v = np.asarray(speeds, dtype=float)
    if t.ndim != 1 or t.shape != v.shape or t.size < 3:
        raise SpeedFitRefused("need at least 3 (cycle time, speed) pairs of equal length")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v)) and np.all(t > 0)):
        raise SpeedFitRefused("cycle times must be positive and all values finite")
    distinct = np.unique(t)
    if distinct.size == 1:
        raise SpeedFitRefused(f"every cycle time is {distinct[0]:g} s: the pairs cannot show how speed changes with it")
    if distinct.size < 3:
        raise SpeedFitRefused(f"only {distinct.size} distinct cycle times: A, B and K need three or more")

    model = _SeparableFit(t, v)
    span = float(distinct[-1] - distinct[0])
    grid = np.arange(-_KAPPA_MAX, _KAPPA_MAX + _KAPPA_STEP / 2, _KAPPA_STEP) / span
    i = int(np.argmin([model.sse(float(k)) for k in grid]))
    if i == 0 or i == grid.size - 1:
        raise SpeedFitRefused(
            f"the fit did not converge: the residual keeps falling as K goes to {'-' if i == 0 else '+'}infinity"
            " (the pairs do not follow an exponential)"
        )
    bracket = (float(grid[i - 1]), float(grid[i + 1]))
    k, lo, hi = _golden_section(model.sse, *bracket, tol=1e-10 / span)
    # S is flat at its minimum: compared values resolve K only to ~sqrt(eps) of it, while
    # dS/dK crosses zero there and its root resolves K to rounding.
    polished = _secant_root(model.stationarity, lo, hi, bracket)
    if abs(model.stationarity(polished)) < abs(model.stationarity(k)):
        k = polished

    if k == 0.0:
        raise SpeedFitRefused("the fit is undetermined: the pairs lie on a straight line, which A exp(K T) + B only approaches as K -> 0")
    c, b_prime, _ = model.solve(k)
    a, b = c / k * math.exp(-k * model.t_mean), b_prime - c / k
    u = np.exp(k * model.tau)
    jac = np.column_stack([u, np.ones_like(u), (c / k) * model.tau * u])
    norms = np.linalg.norm(jac, axis=0)
    sv = np.linalg.svd(jac / norms, compute_uv=False) if np.all(norms > 0) else np.zeros(3)
    if not (np.all(np.isfinite(sv)) and sv[-1] > math.sqrt(np.finfo(float).eps) * sv[0]):
        raise SpeedFitRefused(f"the fit is undetermined (A {a:.3g}, B {b:.3g}, K {k:.3g}): the pairs do not pin the curve")
    return float(a), float(b), float(k)


class GaitDetector:
    """Per-leg detector; feed it ``(t, q)`` every tick."""

    def __init__(self, settings: GaitSettings, dt: float) -> None:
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

"""The one torque-profile function (paper eq. m.3), pure maths.

A parameter vector ``x = [a1, b1, a2, b2, a3, b3]`` places three knots, ``a`` in % of the
gait cycle and ``b`` in Nm of desired *interaction* torque, on the curve through
``(0, 0), (a1, b1), (a2, b2), (a3, b3), (100, 0)``. Each segment between neighbouring
knots ``(x0, y0) -> (x1, y1)`` is two parabolas with their vertices at the knots, joined
at ``xs = x0 + eta (x1 - x0)`` (``eta = 0.5`` in the paper), so the curve is continuous,
has zero slope at every knot, and its extrema are exactly the knots.

Sign convention: the profile's own, the paper's Fig. 2 (maximum ``(a1, b1)`` early in
stance, minimum ``(a3, b3)`` late), fitted to the biological hip moment, so a positive
profile torque is an extension torque by default. ``control.profile_positive`` in
``exo.yaml`` decides, and the daemon maps the curve into its flexion-positive joint
convention in one place (:mod:`exo_protocol.torque_convention`).

The rules of a parameter vector are :class:`exo_protocol.profile.Profile`'s: a function
given plain numbers makes them a profile first, so a bad vector is the same clear
``ValueError`` naming the field, never a NaN.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from exo_protocol.profile import Profile

PARAM_NAMES: tuple[str, ...] = ("a1", "b1", "a2", "b2", "a3", "b3")
PARAM_UNITS: tuple[str, ...] = ("%", "Nm", "%", "Nm", "%", "Nm")
N_PARAMS = 6


def _knot_tuples(p: Profile) -> tuple[tuple[float, ...], tuple[float, ...]]:
    return (0.0, p.a1, p.a2, p.a3, 100.0), (0.0, p.b1, p.b2, p.b3, 0.0)


def knots(x: Profile | ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The five knots ``(0,0), (a1,b1), (a2,b2), (a3,b3), (100,0)`` as (phases %, torques Nm).

    ``x`` is a :class:`Profile` or its six numbers (``ValueError`` naming the field unless
    they make one).
    """
    a, b = _knot_tuples(Profile.of(x))
    return np.array(a), np.array(b)


def torque_at_phase(x: Profile | ArrayLike, phase: ArrayLike, eta: float = 0.5) -> NDArray[np.float64]:
    """Desired interaction torque (Nm) at ``phase`` (% of the gait cycle, any shape).

    Phases are wrapped into [0, 100), so the curve is periodic. ``eta`` in (0, 1) is the
    share of each segment covered by its first parabola.
    """
    if not 0.0 < eta < 1.0:
        raise ValueError(f"eta must be in (0, 1), got {eta}")
    a, b = knots(x)
    ph = np.mod(np.asarray(phase, dtype=float), 100.0)
    seg = np.clip(np.searchsorted(a, ph, side="right") - 1, 0, 3)
    x0, x1 = a[seg], a[seg + 1]
    y0, y1 = b[seg], b[seg + 1]
    xs = x0 + eta * (x1 - x0)
    ys = y0 + eta * (y1 - y0)
    first = ph <= xs
    k0 = (ys - y0) / (xs - x0) ** 2
    k1 = (ys - y1) / (xs - x1) ** 2
    # fancy indexing is Any in numpy's stubs; the knots are float64, so is the curve
    curve: NDArray[np.float64] = np.where(first, k0 * (ph - x0) ** 2 + y0, k1 * (ph - x1) ** 2 + y1)
    return curve


class PhaseCurve:
    """One profile's curve, evaluated one phase at a time in plain Python floats.

    The control loop's form of :func:`torque_at_phase`: the knots and the parabolas'
    coefficients are worked out once (a few microseconds, no numpy), then a call is three
    comparisons and one parabola, with no table to build when the speed (and so the
    parameters) change. Equal to :func:`torque_at_phase` to rounding.
    """

    __slots__ = ("params", "_a1", "_a2", "_a3", "_segments")

    def __init__(self, params: Profile, eta: float = 0.5) -> None:
        """``params``: the profile (a valid curve by construction); ``eta`` in (0, 1)."""
        if not 0.0 < eta < 1.0:
            raise ValueError(f"eta must be in (0, 1), got {eta}")
        a, b = _knot_tuples(params)
        self.params = params
        self._a1, self._a2, self._a3 = a[1], a[2], a[3]
        segs = []
        for i in range(4):
            x0, x1, y0, y1 = a[i], a[i + 1], b[i], b[i + 1]
            xs, ys = x0 + eta * (x1 - x0), y0 + eta * (y1 - y0)
            segs.append((x0, x1, y0, y1, xs, (ys - y0) / (xs - x0) ** 2, (ys - y1) / (xs - x1) ** 2))
        self._segments = tuple(segs)

    def __call__(self, phase_pct: float) -> float:
        """Desired interaction torque (Nm) at ``phase_pct`` (% of the cycle, wrapped into [0, 100))."""
        ph = phase_pct % 100.0
        if ph < self._a2:
            seg = self._segments[0] if ph < self._a1 else self._segments[1]
        else:
            seg = self._segments[2] if ph < self._a3 else self._segments[3]
        x0, x1, y0, y1, xs, k0, k1 = seg
        if ph <= xs:
            return k0 * (ph - x0) * (ph - x0) + y0
        return k1 * (ph - x1) * (ph - x1) + y1


def torque_curves(xs: ArrayLike, phase: ArrayLike, eta: float = 0.5) -> NDArray[np.float64]:
    """Curves of many parameter sets at once: ``xs`` (n, 6) (profiles, or rows of six numbers),
    ``phase`` (p,) -> (n, p) Nm.

    Vectorized over parameter sets; used where thousands of profiles are compared, so the
    sets are screened in bulk and only a set that fails is made a :class:`Profile`, for its
    error.
    """
    arr = np.atleast_2d(np.asarray(xs, dtype=float))
    if arr.ndim != 2 or arr.shape[1] != N_PARAMS:
        raise ValueError(f"expected parameter sets of shape (n, 6), got {arr.shape}")
    n = arr.shape[0]
    a = np.column_stack([np.zeros(n), arr[:, 0], arr[:, 2], arr[:, 4], np.full(n, 100.0)])
    b = np.column_stack([np.zeros(n), arr[:, 1], arr[:, 3], arr[:, 5], np.zeros(n)])
    fine = np.all(np.isfinite(arr), axis=1) & np.all(np.diff(a, axis=1) > 0, axis=1)
    if not np.all(fine):
        bad = int(np.argmax(~fine))
        try:
            Profile.of(arr[bad])
        except ValueError as err:
            raise ValueError(f"parameter set {bad}: {err}") from None
    ph = np.mod(np.asarray(phase, dtype=float), 100.0)[None, :]
    seg = np.zeros((n, ph.shape[1]), dtype=int)
    for j in (1, 2, 3):
        seg += ph >= a[:, j : j + 1]
    rows = np.arange(n)[:, None]
    x0, x1 = a[rows, seg], a[rows, seg + 1]
    y0, y1 = b[rows, seg], b[rows, seg + 1]
    xm = x0 + eta * (x1 - x0)
    ym = y0 + eta * (y1 - y0)
    curves: NDArray[np.float64] = np.where(
        ph <= xm, (ym - y0) / (xm - x0) ** 2 * (ph - x0) ** 2 + y0, (ym - y1) / (xm - x1) ** 2 * (ph - x1) ** 2 + y1
    )
    return curves


def leg_phase_offset(x: ArrayLike, fixed_offset_pct: float | None = None) -> float:
    """Phase lag (%) of the right leg's cycle behind the left's.

    The paper states one parameter set drives both legs with a phase difference of
    ``(a3 - a1)`` %; ``fixed_offset_pct`` (e.g. 50) overrides that where a user wants
    the right leg to follow a fixed half-cycle lag instead.
    """
    if fixed_offset_pct is not None:
        return float(fixed_offset_pct) % 100.0
    arr = np.asarray(x, dtype=float)
    return float(arr[4] - arr[0]) % 100.0


def resample(x: ArrayLike, cycle_time_s: float, sample_time_s: float, eta: float = 0.5) -> NDArray[np.float64]:
    """The curve sampled at ``n = round(T_cycle / t_sample)`` points over one cycle (Nm).

    This is how the daemon stretches the curve with the wearer's cadence: point ``i``
    is the torque at phase ``100 i / n`` %.
    """
    if not (cycle_time_s > 0 and sample_time_s > 0):
        raise ValueError(f"cycle and sample times must be positive, got {cycle_time_s} s and {sample_time_s} s")
    n = max(2, int(round(cycle_time_s / sample_time_s)))
    return torque_at_phase(x, 100.0 * np.arange(n) / n, eta)

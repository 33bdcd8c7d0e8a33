"""A lower bound on the current gait cycle (s) while it is being walked: the cycle's overrun.

A cadence estimator learns a cycle's length only once it is over, so a stride walked slower
than the last (the two slowing strides before a stop, a slowing of pace) is read at the old
speed until it ends. But a cycle that has already lasted longer than the estimator's cycle
time says the wearer is slower now: its length is at least the time walked so far.

Per leg, :class:`CycleOverrun` keeps the last two crossings of the hip angle through the gait
detector's reference (down at the gait event, up in the swing; re-armed by ``hysteresis_rad``
as the detector is). The cycle that ends at the leg's next crossing began at the crossing
before the last, so its length is at least ``now - c[-2]``. :meth:`CycleOverrun.floor` is
the smaller of the two legs' (both must have overrun, so one leg's excursion does not pull
the speed down alone).

The speed estimator's cycle time ``T`` is replaced by ``floor / (1 + m)`` once that is longer
(:func:`overrun_cycle`, ``m`` = ``gait.speed_overrun_margin_pct``): the margin keeps the
stride-to-stride variability of the cadence (about 1 %) out, so in steady walking the estimate
is the estimator's own; a slowdown brings the speed down continuously as it is walked, from
the moment the cycle outlasts ``(1 + m) T``. A speed-up is followed as the estimator follows it
(a shorter cycle cannot be known before it ends). When the overrun lets go (a crossing ends
the long half cycle; the estimator may not yet have seen it), the speed does not jump back:
it rises to the estimator's at most ``speed_overrun_recovery_mps2`` (:class:`OverrunSpeed`),
so the profile the speed picks does not step. Nothing is allocated per tick.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from exo_daemon.gait.cycle_detector import speed_from_cycle

if TYPE_CHECKING:
    from exo_daemon.settings import GaitSettings

LEGS = ("left", "right")


class _LegCrossings:
    """The last two crossings (s) of one leg's hip angle through its reference."""

    __slots__ = ("c1", "c2", "n", "below", "armed")

    def __init__(self) -> None:
        self.forget()

    def forget(self) -> None:
        self.c1 = self.c2 = 0.0  # s, c1 the latest
        self.n = 0  # crossings seen (counted up to 2)
        self.below: bool | None = None
        self.armed = False

    def update(self, t: float, q: float, reference: float, h: float) -> None:
        if self.below is None:
            self.below, self.armed = q < reference, False
            return
        if self.below:
            if q < reference - h:
                self.armed = True
            crossed = self.armed and q > reference
        else:
            if q > reference + h:
                self.armed = True
            crossed = self.armed and q < reference
        if crossed:
            self.c2, self.c1 = self.c1, t
            self.n = min(self.n + 1, 2)
            self.below, self.armed = not self.below, False

    def floor(self, now: float, max_cycle_s: float) -> float | None:
        """The current cycle's length is at least this (s); None before two crossings or after a pause."""
        if self.n < 2 or self.c1 - self.c2 > max_cycle_s:
            return None
        return now - self.c2


class CycleOverrun:
    """Both legs' crossings; :meth:`floor` is the current cycle's lower bound (see the module)."""

    def __init__(self, hysteresis_rad: float, max_cycle_s: float) -> None:
        self.h = hysteresis_rad
        self.max_cycle_s = max_cycle_s
        self.legs = {leg: _LegCrossings() for leg in LEGS}

    def forget(self) -> None:
        """The wearer stopped: the next walk's cycles start afresh."""
        for leg in self.legs.values():
            leg.forget()

    def update(self, leg: str, t: float, q: float, reference: float | None) -> None:
        """One tick of ``leg``: angle ``q`` (rad) and the gait detector's reference (rad) at ``t`` (s)."""
        if reference is not None:
            self.legs[leg].update(t, q, reference, self.h)

    def floor(self, now: float) -> float | None:
        """The smaller of the two legs' floors (s) at ``now``; None unless both have one."""
        lo = None
        for leg in self.legs.values():
            f = leg.floor(now, self.max_cycle_s)
            if f is None:
                return None
            if lo is None or f < lo:
                lo = f
        return lo


def overrun_cycle(cycle_s: float, floor_s: float | None, margin_pct: float) -> float:
    """The cycle time (s) the speed model takes: the estimator's ``cycle_s``, or the floor less
    ``margin_pct`` (%) once the floor is longer than that (continuous where it takes over)."""
    if floor_s is None:
        return cycle_s
    f = floor_s / (1.0 + margin_pct / 100.0)
    return f if f > cycle_s else cycle_s


class OverrunSpeed:
    """The speed (m/s) the loop uses: the estimator's, the overrun's while it acts, and after
    it a rise back to the estimator's at most ``speed_overrun_recovery_mps2`` (see the module)."""

    def __init__(self, settings: GaitSettings, dt: float) -> None:
        self.s = settings
        self.dt = dt
        self.v: float | None = None  # m/s, the overrun's speed or its recovery, None when not acting

    def forget(self) -> None:
        self.v = None

    def speed(self, v_base: float, cycle_s: float, floor_s: float | None) -> tuple[float, float]:
        """(speed m/s, cycle time s) from the estimator's ``v_base`` and ``cycle_s`` and the floor (s)."""
        g = self.s
        c = overrun_cycle(cycle_s, floor_s, g.speed_overrun_margin_pct)
        if self.v is not None:
            self.v += g.speed_overrun_recovery_mps2 * self.dt
        if c != cycle_s:
            v_ov = speed_from_cycle(c, g.speed_a, g.speed_b, g.speed_k)
            if self.v is None or v_ov < self.v:
                self.v = v_ov
        if self.v is None:
            return v_base, cycle_s
        if self.v >= v_base:
            self.v = None
            return v_base, cycle_s
        return self.v, c

"""What one leg's hip angle says about the last gait cycle, updated twice per cycle.

The hip angle ``q`` (rad, flexion +) crosses its running reference (the gait detector's,
:class:`exo_daemon.gait.cycle_detector.GaitDetector`) downwards once per cycle (the gait
event, hip extension) and upwards once (the swing). :class:`StrideKinematics` splits the
cycle at both crossings into two halves and keeps, per half, its duration, the extreme
angle (the trough in the half after the downward crossing, the peak in the other), the
largest flexion velocity and the sum of the angle. At each crossing the last two halves
are one whole cycle ending now, so :meth:`StrideKinematics.update` returns
:class:`StrideFeatures` of that cycle twice per cycle, half a cycle after the previous ones:

* ``period_s``: the cycle time (s), the two halves' durations;
* ``range_rad``: peak minus trough (rad): the thigh swings further in longer strides;
* ``peak_flexion_velocity_rad_s``: the largest flexion velocity (rad/s, > 0) of the swing;
* ``mean_rad``: the mean angle over the cycle (rad): more hip flexion uphill.

A crossing counts only once the angle has moved ``hysteresis_rad`` beyond the reference
since the previous crossing the other way (as the detector's re-arming), so noise at a
crossing is not a half cycle. Nothing is allocated per tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from exo_daemon.settings import GaitSettings


@dataclass(frozen=True)
class StrideFeatures:
    """One leg's last gait cycle, ending at a crossing (see the module's docstring)."""

    period_s: float  # s
    range_rad: float  # rad, peak - trough
    peak_flexion_velocity_rad_s: float  # rad/s, the largest flexion (+) velocity
    mean_rad: float  # rad, the mean angle
    at_event: bool  # True: the cycle ends at the downward crossing (the gait event)


def of_a_stride(f: StrideFeatures, g: GaitSettings) -> bool:
    """Is ``f`` a cycle of walking: a period within ``[min_cycle_s, max_cycle_s]`` (s) and a hip
    range of at least ``min_stride_range_rad`` (rad), as the walking gate asks of a stride?"""
    return g.min_cycle_s <= f.period_s <= g.max_cycle_s and f.range_rad >= g.min_stride_range_rad


class _Half:
    """Running figures of one half cycle."""

    __slots__ = ("start", "lo", "hi", "vmax", "qsum", "n")

    def __init__(self, start: float) -> None:
        self.reset(start)

    def reset(self, start: float) -> None:
        self.start = start
        self.lo, self.hi, self.vmax = math.inf, -math.inf, -math.inf
        self.qsum, self.n = 0.0, 0

    def add(self, q: float, qd: float) -> None:
        if q < self.lo:
            self.lo = q
        if q > self.hi:
            self.hi = q
        if qd > self.vmax:
            self.vmax = qd
        self.qsum += q
        self.n += 1


class StrideKinematics:
    """One leg's cycle features at each crossing of its reference angle."""

    def __init__(self, hysteresis_rad: float, max_cycle_s: float) -> None:
        self.h = hysteresis_rad
        self.max_half_s = max_cycle_s  # s: a half longer than a whole plausible cycle is no half
        self.below = False  # the last crossing was downwards
        self._armed = False  # the angle has gone h beyond the reference since the last crossing
        self._cur = _Half(0.0)
        self._prev = _Half(0.0)
        self._prev_ok = False  # _prev is a complete half
        self._started = False

    def forget(self) -> None:
        """The wearer stopped: the next cycle starts afresh."""
        self._prev_ok = self._started = False

    def update(self, t: float, q: float, qd: float, reference: float) -> StrideFeatures | None:
        """One tick: angle ``q`` (rad), velocity ``qd`` (rad/s), reference (rad) at ``t`` (s).
        The features of the cycle ending now if the angle crossed its reference, else None."""
        cur = self._cur
        if not self._started:
            self._started, self.below, self._armed = True, q < reference, False
            cur.reset(t)
        if self.below:
            if q < reference - self.h:
                self._armed = True
            crossed = self._armed and q > reference
        else:
            if q > reference + self.h:
                self._armed = True
            crossed = self._armed and q < reference
        if not crossed:
            cur.add(q, qd)
            return None
        out = None
        if self._prev_ok and t - self._prev.start <= 2.0 * self.max_half_s and t - cur.start <= self.max_half_s:
            prev = self._prev
            n = prev.n + cur.n
            out = StrideFeatures(
                period_s=t - prev.start,
                range_rad=max(prev.hi, cur.hi) - min(prev.lo, cur.lo),
                peak_flexion_velocity_rad_s=max(prev.vmax, cur.vmax),
                mean_rad=(prev.qsum + cur.qsum) / n if n else q,
                at_event=not self.below,  # crossing downwards now
            )
        # The half just ended becomes the previous one; the objects swap, nothing is allocated.
        self._prev, self._cur = cur, self._prev
        self._prev_ok = t - cur.start <= self.max_half_s and cur.n > 0
        self._cur.reset(t)
        self._cur.add(q, qd)
        self.below, self._armed = not self.below, False
        return out

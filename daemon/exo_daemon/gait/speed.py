"""Walking speed from the recognized strides of both legs (``gait.speed_estimator: stride``).

The paper's estimator (``cadence``, :meth:`exo_daemon.control.loop.ControlLoop.speed_estimate`)
puts the mean of each leg's last cycle times into ``v = A exp(K T) + B``. Its cycles include
every plausible one, so a curb or a stumble (one cycle 30-50 % longer or shorter) moves the
estimate by 0.2-0.4 m/s for a stride or two, and each leg's average follows a change only
once that leg has completed a cycle.

This estimator uses the same model and what the encoder alone says about the strides:

* only the cycles the walking gate recognized (:class:`exo_daemon.gait.walking.WalkingGate`:
  plausible period, a hip range of a stride, the legs alternating);
* a cycle that differs from the median of the last ``REFERENCE_CYCLES`` accepted ones by
  more than ``irregular_stride_pct`` is held back. Both legs' cycles overlap an irregular stride, so it takes a third cycle: once
  ``CONFIRM`` held cycles agree with each other (within half that threshold), they are taken,
  a change of pace a stride and a half late; a cycle back near the accepted ones drops the
  held ones (a curb, a stumble, a stride of a start or a stop);
* the two legs' cycles in one sequence (a new cycle every step, not every stride), and their
  median over the last ``average_cycles``: a cycle that slipped past the hold moves it
  little, and a change of pace is followed within ``average_cycles / 2`` cycles, about a
  stride at the default 4 (the per-leg detector's mean of 4 cycles per leg spans 4 strides,
  restarted by a change beyond ``change_threshold_pct``).

What neither estimator sees from the cycle times: a slope. Up or down a slope the wearer
takes shorter strides at much the same cadence, so a speed from the cadence alone is too high
there. With ``gait.slope_correction`` the loop takes the grade that the mean hip angle of the
last strides shows out of either estimator's speed (:mod:`exo_daemon.gait.slope`).
"""

from __future__ import annotations

import statistics
from collections import deque
from typing import TYPE_CHECKING

from exo_daemon.gait.cycle_detector import speed_from_cycle

if TYPE_CHECKING:
    from exo_daemon.settings import GaitSettings


REFERENCE_CYCLES = 6  # accepted cycles (both legs) whose median a new one is judged against
CONFIRM = 3  # held cycles (both legs) that confirm a change beyond irregular_stride_pct


class StrideSpeed:
    """Speed (m/s) from the recognized cycle times (s) of both legs."""

    def __init__(self, settings: GaitSettings) -> None:
        self.s = settings
        self.cycles: deque[float] = deque(maxlen=settings.average_cycles)
        self._held: list[float] = []
        self._recent: deque[float] = deque(maxlen=REFERENCE_CYCLES)  # s, accepted cycles (not restarted by a change)

    def forget(self) -> None:
        """The wearer stopped: the next walk starts afresh."""
        self.cycles.clear()
        self._held = []
        self._recent.clear()

    def cycle(self, period_s: float) -> None:
        """A recognized cycle of either leg."""
        s = self.s
        irr = s.irregular_stride_pct / 100.0
        ref = statistics.median(self._recent) if self._recent else None
        if ref is None or abs(period_s - ref) <= irr * ref:
            self._held = []
            self._accept(period_s)
            return
        held = self._held = [*self._held[-(CONFIRM - 1) :], period_s]
        if len(held) == CONFIRM and all(abs(p - period_s) <= irr / 2 * period_s for p in held):
            self._held = []
            self.cycles.clear()  # confirmed: a change of pace
            self._recent.clear()
            for p in held:
                self._accept(p)

    def _accept(self, period_s: float) -> None:
        self.cycles.append(period_s)
        self._recent.append(period_s)

    @property
    def cycle_time(self) -> float | None:
        """Median of the last accepted cycles (s), None before the first."""
        return statistics.median(self.cycles) if self.cycles else None

    def speed(self) -> tuple[float | None, float | None]:
        """(speed m/s, cycle time s), or (None, None) before the first accepted cycle."""
        ct = self.cycle_time
        if ct is None:
            return None, None
        g = self.s
        return speed_from_cycle(ct, g.speed_a, g.speed_b, g.speed_k), ct

"""Clocks the control loop is given: real time on hardware, simulated time in tests and demos."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Protocol


class Clock(Protocol):
    """What the control loop needs of a clock: the time, and a wait until a deadline (s).

    ``realtime`` says whether it is the wall clock: the loop then takes its real-time
    thread settings (priority, CPU, wake-up latency) and runs the stride fits' helper.
    """

    realtime: bool

    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


class DeadlineSchedule:
    """Deadlines ``start + k * period``: a tick that ends after its deadline is a miss, and
    the schedule then skips every deadline already past: the next tick waits for the first
    one still ahead and so has a whole period, rather than bursting to catch up or starting
    at once in a slot that is partly gone (which made one stall cost two misses).

    Each miss is also told apart by its cause: a **late start** when the tick began more
    than half a period after it was due: the thread was not running, because the scheduler
    or, on a virtual machine, the hypervisor had the CPU; an **overrun** otherwise: the
    tick's own work, or a stall inside it, outlasted the period.
    """

    def __init__(self, period_s: float, start: float) -> None:
        self.period = period_s
        self.next_t = start  # s, when the next tick is due
        self.misses = 0
        self.late_starts = 0
        self.max_late_s = 0.0  # the latest start seen (s after it was due)

    def tick_done(self, now: float, started: float | None = None) -> bool:
        """Advance to the next deadline after a tick that ended at ``now``; True if it missed.

        ``started``: when the tick began (s), to classify a miss; None counts no late start.
        """
        late = 0.0 if started is None else started - self.next_t
        if late > self.max_late_s:
            self.max_late_s = late
        self.next_t += self.period
        if now <= self.next_t:
            return False
        self.misses += 1
        if late > 0.5 * self.period:
            self.late_starts += 1
        self.next_t += (math.floor((now - self.next_t) / self.period) + 1) * self.period
        return True

    @property
    def overruns(self) -> int:
        """Misses whose tick began on time: the tick's own work (or a stall inside it)."""
        return self.misses - self.late_starts


class RealClock:
    """Monotonic wall time; :meth:`sleep_until` sleeps, then spins the last ``spin_s``.

    The kernel wakes a sleeping thread 50-100 us late on a stock kernel, so the final
    stretch is spun (costs CPU, buys punctual ticks).
    """

    realtime: bool = True  # the loop applies its real-time thread settings on this clock

    def __init__(self, spin_s: float = 0.0003) -> None:
        self.spin_s = spin_s

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        remaining = t - time.monotonic()
        if remaining > self.spin_s:
            time.sleep(remaining - self.spin_s)
        while time.monotonic() < t:
            pass


class SimClock:
    """Simulated time: :meth:`sleep_until` advances the simulation instead of waiting.

    ``on_advance(dt)`` is called with the time to simulate (the simulated exo's physics),
    so a loop on this clock runs as fast as the computer allows.
    """

    realtime: bool = False

    def __init__(self, on_advance: Callable[[float], None] | None = None, start: float = 0.0, pace: float | None = None) -> None:
        """``pace``: simulated seconds per wall second (e.g. 5); None runs as fast as possible."""
        self.t = start
        self.on_advance = on_advance
        self.pace = pace
        self._wall0 = time.monotonic()
        self._t0 = start

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        if t > self.t:
            if self.on_advance is not None:
                self.on_advance(t - self.t)
            self.t = t
            if self.pace:
                ahead = self._wall0 + (t - self._t0) / self.pace - time.monotonic()
                if ahead > 0.001:
                    time.sleep(ahead)

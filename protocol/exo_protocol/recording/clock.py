"""One clock per recording: every MCAP log time on the clock of the file's own data.

A record is logged at its own time (``t_wall``, s since the Unix epoch by its sender's wall
clock). The file's clock is set by the first record; from then on the recorder knows where
that clock should be now: the newest log time written plus the recorder's
``CLOCK_MONOTONIC`` time since (:meth:`FileClock.expected`). A record that lies more than
``guard_s`` before the first log time or after that expectation is on another clock (a
sender whose wall clock was never set, a generator that stamps with today's time records
dated days earlier): it is written at the expected time instead, its own stamps kept in the
record, and counted (:attr:`FileClock.off_clock`, :attr:`FileClock.last`). Records out of
order within the span (a heart-rate strap's notifications written after the walk) are
theirs to keep: out-of-order log times are valid MCAP and Foxglove sorts them.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class FileClock:
    """The file's clock; :meth:`place` gives each record's log time (ns)."""

    guard_s: float = 600.0  # s a record may lie outside the file's span before it is taken as on another clock
    first_ns: int | None = None
    newest_ns: int | None = None
    newest_mono: float = 0.0  # s, CLOCK_MONOTONIC when newest_ns was written
    off_clock: int = 0  # records written at the expected time instead of their own
    last: str = ""  # the last such record: its topic and how far off it was

    def expected_ns(self, mono: float) -> int | None:
        """Where the file's clock is at ``mono`` (s, CLOCK_MONOTONIC); None before the first record."""
        if self.newest_ns is None:
            return None
        return self.newest_ns + max(0, round((mono - self.newest_mono) * 1e9))

    def place(self, topic: str, own_ns: int | None, mono: float, fallback_ns: int) -> int:
        """The log time (ns) of a record of ``topic`` whose own time is ``own_ns`` (None: it has
        none, ``fallback_ns``, the recorder's wall clock, is used unless the file has a clock)."""
        expected = self.expected_ns(mono)
        t = own_ns
        if t is None:
            t = fallback_ns if expected is None else expected
        elif expected is not None and self.first_ns is not None:
            guard = int(self.guard_s * 1e9)
            if t < self.first_ns - guard or t > expected + guard:
                self.off_clock += 1
                self.last = f"{topic}: {(t - expected) / 1e9:+.1f} s off the recording's clock, written at the recording's time"
                t = expected
        if self.first_ns is None:
            self.first_ns = t
        if self.newest_ns is None or t >= self.newest_ns:
            self.newest_ns, self.newest_mono = t, mono
        return t

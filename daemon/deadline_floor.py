"""The machine's own deadline-miss floor: a loop with the daemon's period and busy time but no work.

On a shared or virtual machine the scheduler (or the hypervisor) sometimes takes the CPU
away for milliseconds; no code can meet a deadline then. Benchmarks print this floor next
to the daemon's deadline misses, so "the daemon adds misses" and "the machine drops
ticks" can be told apart. Same clock, same spin, the same real-time settings and the same
:class:`daemon.clock.DeadlineSchedule` as :meth:`daemon.control_loop.ControlLoop.run`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence

from daemon.clock import DeadlineSchedule, RealClock
from daemon.realtime_thread import RealtimeThread


def _busy(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def measure_floor(
    period_s: float,
    busy_s: float,
    seconds: float,
    rt_priority: int = 0,
    cpus: Sequence[int] | None = None,
    cpu_latency_us: int | None = None,
) -> dict:
    """Run the empty loop for ``seconds`` in a thread with the control thread's real-time
    settings (:class:`daemon.realtime_thread.RealtimeThread`: SCHED_FIFO ``rt_priority`` if
    > 0, ``cpus``, ``cpu_latency_us``)."""
    result: dict = {}

    def run() -> None:
        with RealtimeThread(rt_priority, cpus, cpu_latency_us):
            _loop()

    def _loop() -> None:
        clock = RealClock()
        ticks = misses = 0
        schedule = DeadlineSchedule(period_s, clock.now())
        end = schedule.next_t + seconds
        while schedule.next_t < end:
            _busy(busy_s)
            ticks += 1
            misses += schedule.tick_done(clock.now())
            clock.sleep_until(schedule.next_t)
        result.update(ticks=ticks, deadline_misses=misses, deadline_miss_pct=100.0 * misses / max(ticks, 1))

    th = threading.Thread(target=run, name="deadline-floor")
    th.start()
    th.join()
    return result

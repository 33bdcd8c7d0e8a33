"""The machine's own deadline-miss floor: a loop with the daemon's period and busy time but none of its work.

On a shared or virtual machine the scheduler (or the hypervisor) sometimes takes the CPU
away for milliseconds; no code can meet a deadline then. Benchmarks print this floor next
to the daemon's deadline misses, so "the daemon adds misses" and "the machine drops
ticks" can be told apart. Same clock, same spin, the same real-time settings and the same
:class:`exo_daemon.control.clock.DeadlineSchedule` as :meth:`exo_daemon.control.loop.ControlLoop.run`.
"""

from __future__ import annotations

import statistics
import threading
import time
from collections.abc import Callable, Sequence

from exo_daemon.control.clock import DeadlineSchedule, RealClock
from exo_daemon.control.realtime_thread import RealtimeThread


def _work(n: int) -> float:
    """A fixed amount of pure-Python arithmetic (``n`` steps): the floor's stand-in for a tick."""
    acc = 0.0
    for i in range(n):
        acc += i * 0.5
    return acc


def _time_work(n: int) -> float:
    """Seconds one call of ``_work(n)`` takes now (perf_counter)."""
    t0 = time.perf_counter()
    _work(n)
    return time.perf_counter() - t0


def calibrate_work(busy_s: float, trials: int = 200, time_work: Callable[[int], float] = _time_work) -> int:
    """Steps of :func:`_work` that take about ``busy_s`` (s), from the median of ``trials``
    timings of 1000 steps; ``time_work(n)`` returns one timing in s (the real one by default)."""
    n = 1000
    per_step = statistics.median(time_work(n) for _ in range(trials)) / n
    return max(1, round(busy_s / per_step))


def measure_floor(
    period_s: float,
    busy_s: float,
    seconds: float,
    rt_priority: int = 0,
    cpus: Sequence[int] | None = None,
    cpu_latency_us: int | None = None,
) -> dict:
    """Run the empty loop for ``seconds`` in a thread with the control thread's real-time
    settings (:class:`exo_daemon.control.realtime_thread.RealtimeThread`: SCHED_FIFO ``rt_priority`` if
    > 0, ``cpus``, ``cpu_latency_us``).

    Each tick does a fixed amount of work calibrated to take ``busy_s`` at the start, and
    its time is kept: ``work_us_median`` and ``work_us_p99`` are how much the machine alone
    stretches a tick's compute (on a quiet core the two are close).
    """
    result: dict = {}

    def run() -> None:
        with RealtimeThread(rt_priority, cpus, cpu_latency_us):
            _loop()

    def _loop() -> None:
        n = calibrate_work(busy_s)
        clock = RealClock()
        ticks = 0
        work: list[float] = []
        schedule = DeadlineSchedule(period_s, clock.now())
        end = schedule.next_t + seconds
        while schedule.next_t < end:
            t_start = clock.now()
            t0 = time.perf_counter()
            _work(n)
            work.append(time.perf_counter() - t0)
            ticks += 1
            schedule.tick_done(clock.now(), t_start)
            clock.sleep_until(schedule.next_t)
        work.sort()
        result.update(
            ticks=ticks,
            deadline_misses=schedule.misses,
            late_starts=schedule.late_starts,
            max_late_us=1e6 * schedule.max_late_s,
            deadline_miss_pct=100.0 * schedule.misses / max(ticks, 1),
            work_s=work,
            work_us_median=1e6 * work[len(work) // 2] if work else float("nan"),
            work_us_p99=1e6 * work[min(len(work) - 1, int(0.99 * len(work)))] if work else float("nan"),
        )

    th = threading.Thread(target=run, name="deadline-floor")
    th.start()
    th.join()
    return result

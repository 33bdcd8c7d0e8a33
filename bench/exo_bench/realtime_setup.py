"""What the real-time benchmarks share: their real-time arguments and how they split this machine's cores.

``exo bench control``, ``exo bench net`` and ``exo bench panel`` run the daemon in real time
on a machine that also hosts what, on the exo, lives elsewhere (the motors, the laptop's
programs). ``--cpu-split`` gives the control thread CPU 0 and the rest the other cores; each
benchmark says which rest it means.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable

from exo_bench.cpu_confine import CpuConfinement


def add_realtime_arguments(ap: argparse.ArgumentParser, split_help: str) -> None:
    """``--rt-priority`` (SCHED_FIFO of the control thread, default 50 as on the SBC) and
    ``--cpu-split`` (default with >= 2 cores). Without the priority the control thread shares
    CPU 0 with the daemon's other threads on equal terms (docs/measurements/)."""
    ap.add_argument(
        "--rt-priority",
        type=int,
        default=50,
        help="SCHED_FIFO priority of the control thread, as on the SBC (0: normal; refused without permission, then normal)",
    )
    ap.add_argument("--cpu-split", action=argparse.BooleanOptionalAction, default=(os.cpu_count() or 1) >= 2, help=split_help)


def other_cpus() -> set[int]:
    """The CPUs this process may use, but CPU 0 (CPU 0 itself on a one-core machine)."""
    return (os.sched_getaffinity(0) - {0}) or {0}


def place_motors(dm, cpus: set[int] | None) -> None:
    """Pin the simulated motors' process of daemon ``dm`` to ``cpus`` (None or empty: leave
    it; motors in a thread have no process to pin)."""
    if cpus and getattr(dm.motors.sim, "pid", None) is not None:
        os.sched_setaffinity(dm.motors.sim.pid, cpus)


def laptop_side(cpus: set[int] | CpuConfinement | None, nice: int = 0) -> Callable[[], None]:
    """A ``preexec_fn`` that puts a child on the laptop's share of this machine at niceness ``nice``.

    ``cpus``: a set of CPUs (plain affinity: a thread that later sets its own can leave it),
    a :class:`CpuConfinement` (its cpuset, where one could be made, holds every thread of the
    child; else its CPUs as plain affinity), or None (any CPU).
    """

    def place() -> None:
        if isinstance(cpus, CpuConfinement):
            cpus.join()
        elif cpus:
            os.sched_setaffinity(0, cpus)
        if nice:
            os.nice(nice)

    return place

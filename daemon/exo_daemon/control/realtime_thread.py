"""Real-time settings of the calling thread, applied for a span and then undone.

Three settings make a 1 kHz Python loop punctual on Linux, each optional:

- **SCHED_FIFO** at ``priority`` (1-99): nothing of normal priority (Zenoh, the panel, a
  log writer) can preempt the thread. The thread only: the rest of the process stays normal.
- **CPU affinity** ``cpus``: keep the thread on cores of its own (on the SBC, e.g. a core
  kept free of other work with ``isolcpus=``); the motors' process in simulation goes elsewhere.
- **CPU wake-up latency** ``cpu_latency_us`` through ``/dev/cpu_dma_latency`` (the kernel's
  PM QoS request, held as long as the file is open, as ``cyclictest`` does): at 0 the idle CPU
  polls instead of entering a sleep state, so the next tick does not start on a core that
  slept (on a virtual machine, one handed back to the host) with cold caches. The price is
  an idle core that stays powered, negligible beside two hip motors. ``exo bench control
  --cpu-latency-us -1`` measures the daemon without it (docs/decisions/core.md).

A setting that cannot be applied (no permission, no such device) is logged and skipped;
:attr:`RealtimeThread.applied` says what took effect. Closing restores the thread's previous
policy and affinity and drops the latency request.
"""

from __future__ import annotations

import logging
import os
import struct
from collections.abc import Sequence

log = logging.getLogger("exo.realtime")
CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"


class RealtimeThread:
    """Context manager: the calling thread runs with these settings until :meth:`close`."""

    def __init__(
        self,
        priority: int = 0,
        cpus: Sequence[int] | None = None,
        cpu_latency_us: int | None = None,
        latency_device: str = CPU_LATENCY_DEVICE,
    ) -> None:
        """``priority``: SCHED_FIFO 1-99, 0 leaves the policy alone; ``cpus``: allowed CPU
        numbers, empty or None leaves the affinity alone; ``cpu_latency_us``: PM QoS wake-up
        latency in us, None makes no request."""
        if not 0 <= priority <= 99:
            raise ValueError(f"SCHED_FIFO priority is 1-99 (0: none), got {priority}")
        if cpu_latency_us is not None and cpu_latency_us < 0:
            raise ValueError(f"cpu_latency_us must be >= 0, got {cpu_latency_us}")
        self.applied: dict[str, object] = {}
        self._old_sched: tuple[int, os.sched_param] | None = None
        self._old_cpus: set[int] | None = None
        self._latency_fd: int | None = None
        if priority > 0:
            try:
                old = (os.sched_getscheduler(0), os.sched_getparam(0))
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
                self._old_sched = old
                self.applied["sched_fifo"] = priority
            except OSError as err:
                log.warning("cannot raise the thread to SCHED_FIFO %d: %s", priority, err)
        if cpus:
            try:
                old_cpus = os.sched_getaffinity(0)
                os.sched_setaffinity(0, set(cpus))
                self._old_cpus = old_cpus
                self.applied["cpus"] = sorted(cpus)
            except OSError as err:
                log.warning("cannot pin the thread to CPUs %s: %s", list(cpus), err)
        if cpu_latency_us is not None:
            try:
                fd = os.open(latency_device, os.O_WRONLY)
                try:
                    os.write(fd, struct.pack("i", cpu_latency_us))
                except OSError:
                    os.close(fd)
                    raise
                self._latency_fd = fd
                self.applied["cpu_latency_us"] = cpu_latency_us
            except OSError as err:
                log.warning("cannot request %d us CPU latency through %s: %s", cpu_latency_us, latency_device, err)

    def close(self) -> None:
        """Drop the latency request, restore the previous affinity and policy (idempotent)."""
        if self._latency_fd is not None:
            os.close(self._latency_fd)
            self._latency_fd = None
        if self._old_cpus is not None:
            try:
                os.sched_setaffinity(0, self._old_cpus)
            except OSError as err:
                log.warning("cannot restore the thread's CPU affinity: %s", err)
            self._old_cpus = None
        if self._old_sched is not None:
            try:
                os.sched_setscheduler(0, *self._old_sched)
            except OSError as err:
                log.warning("cannot restore the thread's scheduling policy: %s", err)
            self._old_sched = None

    def __enter__(self) -> RealtimeThread:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

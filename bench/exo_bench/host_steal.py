"""Hypervisor steal time per CPU, from ``/proc/stat``: how long the host ran something else.

On a virtual machine the host can take a virtual CPU away for milliseconds while a thread
on it is runnable; the guest's kernel counts that time as *steal* (the 8th number of each
``cpuN`` line of ``/proc/stat``, in clock ticks of ``USER_HZ``, 10 ms on Linux). No code in
the guest can meet a deadline that falls in such a gap, so the benchmarks print the steal on
the control thread's CPUs beside its deadline misses. On the SBC (no hypervisor) it is 0.

The resolution is a clock tick: a window's figure is good to about 10 ms per CPU.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

PROC_STAT = Path("/proc/stat")
STEAL_FIELD = 8  # "cpuN user nice system idle iowait irq softirq steal ..."


def parse_steal_ticks(stat_text: str) -> dict[int, int]:
    """Steal per CPU number, in ``USER_HZ`` ticks, from the text of ``/proc/stat``.

    A kernel without the steal column (before 2.6.11) gives 0. ValueError if a ``cpuN``
    line's numbers are not integers.
    """
    out: dict[int, int] = {}
    for line in stat_text.splitlines():
        if not line.startswith("cpu") or line.startswith("cpu "):
            continue
        fields = line.split()
        cpu = fields[0][3:]
        if not cpu.isdigit():
            continue
        try:
            out[int(cpu)] = int(fields[STEAL_FIELD]) if len(fields) > STEAL_FIELD else 0
        except ValueError as err:
            raise ValueError(f"/proc/stat line {fields[0]!r}: {err}") from None
    return out


class StealMeter:
    """Steal time on ``cpus`` since the meter was made or last :meth:`lap` (s).

    ``cpus``: CPU numbers (None or empty: every CPU). Where ``/proc/stat`` cannot be read
    (not Linux), :attr:`available` is False and every reading is NaN.
    """

    def __init__(self, cpus: Iterable[int] | None = None, stat_path: Path = PROC_STAT) -> None:
        self.cpus = sorted(set(cpus)) if cpus else None
        self.stat_path = stat_path
        self.tick_s = 1.0 / os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 0.01
        self._last = self._read()
        self.available = self._last is not None

    def _read(self) -> int | None:
        try:
            per_cpu = parse_steal_ticks(self.stat_path.read_text())
        except (OSError, ValueError):
            return None
        if self.cpus is None:
            return sum(per_cpu.values())
        return sum(per_cpu.get(c, 0) for c in self.cpus)

    def lap(self) -> float:
        """Seconds of steal on the meter's CPUs since the previous lap (NaN if unavailable)."""
        now = self._read()
        if now is None or self._last is None:
            self._last = now
            return float("nan")
        ticks, self._last = now - self._last, now
        return ticks * self.tick_s

"""What ran on one CPU besides its threads: interrupts, inter-processor calls, softirqs, steal.

Read from Linux's ``/proc/interrupts``, ``/proc/softirqs`` and ``/proc/stat``, so a benchmark
can say what happened on the exo's core while something else ran on the other cores. The
counters are since boot; :func:`difference` of two :func:`snapshot` s gives a window's.
Where a file is missing (not Linux) the snapshot has no entries from it.
"""

from __future__ import annotations

import os
from pathlib import Path

#: ``/proc/stat`` fields after the CPU name, in order (units of USER_HZ ticks).
_STAT_FIELDS = ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal")


def _column(path: Path, cpu: int, prefix: str) -> dict[str, int]:
    """One CPU's column of a per-CPU table file, keyed ``prefix + row label``."""
    try:
        lines = path.read_text().splitlines()
    except OSError:
        return {}
    header = lines[0].split() if lines else []
    name = f"CPU{cpu}"
    if name not in header:
        return {}
    col = header.index(name)
    out = {}
    for line in lines[1:]:
        label, _, rest = line.partition(":")
        fields = rest.split()
        if len(fields) >= len(header) and fields[col].isdigit():  # not the machine-wide ERR / MIS rows
            desc = " ".join(fields[len(header) :])
            out[f"{prefix}{label.strip()} {desc}".strip()] = int(fields[col])
    return out


def _stat(cpu: int) -> dict[str, int]:
    try:
        lines = Path("/proc/stat").read_text().splitlines()
    except OSError:
        return {}
    for line in lines:
        fields = line.split()
        if fields and fields[0] == f"cpu{cpu}":
            return {f"stat {k} (ticks)": int(v) for k, v in zip(_STAT_FIELDS, fields[1:])}
    return {}


def snapshot(cpu: int) -> dict[str, int]:
    """CPU ``cpu``'s interrupt, softirq and time counters now (since boot)."""
    return _column(Path("/proc/interrupts"), cpu, "irq ") | _column(Path("/proc/softirqs"), cpu, "softirq ") | _stat(cpu)


def difference(after: dict[str, int], before: dict[str, int]) -> dict[str, int]:
    """``after - before`` for every counter in both."""
    return {k: after[k] - before[k] for k in after if k in before}


def stat_ms_per_s(counters: dict[str, int], seconds: float) -> dict[str, float]:
    """The ``/proc/stat`` times in ``counters`` as ms per s of the window (``irq``, ``softirq``, ``steal``, ...)."""
    ms_per_tick = 1000.0 / _ticks_per_s()
    return {k.split()[1]: ms_per_tick * v / max(seconds, 1e-9) for k, v in counters.items() if k.startswith("stat ")}


def _ticks_per_s() -> int:
    try:
        return int(os.sysconf("SC_CLK_TCK"))
    except (ValueError, OSError, AttributeError):
        return 100


def most_changed(per_window: dict[str, dict[str, int]], seconds: dict[str, float], n: int = 5) -> list[tuple[str, dict[str, float]]]:
    """The ``n`` interrupt and softirq counters whose rate (per s) differs most, as a ratio, between
    the windows, with each window's rate. ``per_window`` maps a window's name to its summed
    counters, ``seconds`` to its length (s)."""
    if not per_window:
        return []
    names = set.intersection(*(set(c) for c in per_window.values()))
    rates = {k: {w: per_window[w][k] / max(seconds[w], 1e-9) for w in per_window} for k in names if not k.startswith("stat ")}
    rates = {k: r for k, r in rates.items() if max(r.values()) >= 1.0}
    order = sorted(rates, key=lambda k: (max(rates[k].values()) + 1.0) / (min(rates[k].values()) + 1.0), reverse=True)
    return [(k, rates[k]) for k in order[:n]]

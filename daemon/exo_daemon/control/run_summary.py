"""Streaming figures of a run: tracking and speed RMSE, tick compute time, states, faults."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import TypedDict

import numpy as np

from exo_daemon.control.observers import TickSample

COMPUTE_WINDOW = 600_000  # ticks: 10 minutes at 1 kHz


class RunFigures(TypedDict):
    """What :meth:`RunSummary.figures` reports; NaN where a figure had nothing to count."""

    ticks: int
    rmse_estimate_vs_desired_nm: float  # Nm, NDOB estimate vs desired interaction torque
    rmse_true_vs_desired_nm: float  # Nm, true (simulated) vs desired interaction torque; NaN without a true torque
    rmse_estimate_vs_true_nm: float  # Nm, NDOB estimate vs true (simulated) torque, the estimate's own error; NaN without one
    rmse_speed_mps: float  # m/s, speed estimate vs true speed
    tick_compute_us_median: float  # us
    tick_compute_us_p99: float  # us
    tick_compute_us_max: float  # us
    event_ticks: int  # gait-event ticks kept (the last COMPUTE_WINDOW // 100)
    event_tick_compute_us_median: float  # us
    event_tick_compute_us_max: float  # us
    peak_command_nm: float  # Nm, largest |u| sent
    states: dict[str, int]  # ticks per state
    faults: list[str]  # distinct faults, first seen first


@dataclass
class RunSummary:
    """An observer that accumulates figures without keeping samples.

    Compute-time percentiles cover the last ``COMPUTE_WINDOW`` ticks; RMSEs and counts
    cover the whole run.

    Tracking errors count only ticks in ``assist`` with full assistance (not the
    shutdown ramp, nor while the walking gate fades assistance in or out, nor standing) and
    after ``settle_s`` of assistance, so start-up is excluded.
    """

    settle_s: float = 3.0
    ticks: int = 0
    # The last COMPUTE_WINDOW ticks' compute times (a daemon runs for hours: never unbounded).
    compute_s: deque[float] = field(default_factory=lambda: deque(maxlen=COMPUTE_WINDOW))
    event_compute_s: deque[float] = field(default_factory=lambda: deque(maxlen=COMPUTE_WINDOW // 100))  # gait-event ticks
    _sq: dict[str, float] = field(default_factory=lambda: {"est": 0.0, "true": 0.0, "est_true": 0.0, "speed": 0.0})
    _n: dict[str, int] = field(default_factory=lambda: {"track": 0, "true": 0, "speed": 0})
    states: dict[str, int] = field(default_factory=dict)
    faults: list[str] = field(default_factory=list)
    _fault_of: dict[str, str] = field(default_factory=dict)  # kind -> its latest text
    assist_since: float | None = None
    peak_command: float = 0.0
    last: TickSample | None = None

    def offer(self, s: TickSample) -> None:
        self.ticks += 1
        self.last = s
        self.compute_s.append(s.compute_s)
        if s.gait_event:
            self.event_compute_s.append(s.compute_s)
        self.states[s.state] = self.states.get(s.state, 0) + 1
        for kind, f in zip(s.fault_kinds, s.faults):  # one entry per kind, its latest text
            self._fault_of[kind] = f
        if s.faults:
            self.faults = list(self._fault_of.values())
        for leg in s.legs.values():
            self.peak_command = max(self.peak_command, abs(leg.u))
        if s.state != "assist" or s.phase is None or s.stopping or s.assist_share < 1.0:
            self.assist_since = None if s.state != "assist" else self.assist_since
            return
        if self.assist_since is None:
            self.assist_since = s.t
        if s.t - self.assist_since < self.settle_s:
            return
        for leg in s.legs.values():
            self._sq["est"] += (leg.tau_hat - leg.tau_d) ** 2
            if leg.tau_true is not None:
                self._sq["true"] += (leg.tau_true - leg.tau_d) ** 2
                self._sq["est_true"] += (leg.tau_hat - leg.tau_true) ** 2
                self._n["true"] += 1
            self._n["track"] += 1
        if s.speed is not None and s.speed_true is not None:
            self._sq["speed"] += (s.speed - s.speed_true) ** 2
            self._n["speed"] += 1

    @property
    def settled_ticks(self) -> int:
        """Ticks counted in the tracking figures so far (settled, fully assisted)."""
        return self._n["track"] // max(1, len(self.last.legs) if self.last is not None else 1)

    def absorb(self, other: RunSummary) -> None:
        """Add another run's figures to these (a benchmark of several windows reports them as one)."""
        self.ticks += other.ticks
        self.compute_s.extend(other.compute_s)
        self.event_compute_s.extend(other.event_compute_s)
        for k in self._sq:
            self._sq[k] += other._sq[k]
        for k in self._n:
            self._n[k] += other._n[k]
        for state, n in other.states.items():
            self.states[state] = self.states.get(state, 0) + n
        self._fault_of |= other._fault_of
        self.faults = list(self._fault_of.values())
        self.peak_command = max(self.peak_command, other.peak_command)

    def rmse(self, key: str) -> float:
        """RMS of ``key`` (est, true, est_true, speed); NaN with nothing counted (no true torque
        without a simulated plant)."""
        n = self._n[{"speed": "speed", "true": "true", "est_true": "true"}.get(key, "track")]
        return math.sqrt(self._sq[key] / n) if n else float("nan")

    def figures(self) -> RunFigures:
        c = np.array(self.compute_s) * 1e6 if self.compute_s else np.zeros(1)
        ev = np.array(self.event_compute_s) * 1e6 if self.event_compute_s else np.full(1, np.nan)
        return {
            "ticks": self.ticks,
            "rmse_estimate_vs_desired_nm": self.rmse("est"),
            "rmse_true_vs_desired_nm": self.rmse("true"),
            "rmse_estimate_vs_true_nm": self.rmse("est_true"),
            "rmse_speed_mps": self.rmse("speed"),
            "tick_compute_us_median": float(np.median(c)),
            "tick_compute_us_p99": float(np.percentile(c, 99)),
            "tick_compute_us_max": float(c.max()),
            "event_ticks": len(self.event_compute_s),
            "event_tick_compute_us_median": float(np.median(ev)),
            "event_tick_compute_us_max": float(ev.max()),
            "peak_command_nm": self.peak_command,
            "states": dict(self.states),
            "faults": list(self.faults),
        }

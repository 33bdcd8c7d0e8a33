"""Which assistance profile the loop applies: off, the speed-adaptive table, or a fixed trial.

Set from other threads (the network side), read by the control loop every tick. A fixed
trial is checked against the safe bounds before it is accepted; a refused request
changes nothing. The curve of the active parameters is tabulated once per change, so a
tick's look-up is two array reads and a linear interpolation.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

import numpy as np

from daemon.profile_curve import knots, torque_at_phase
from daemon.profile_table import ProfileTable
from daemon.safe_bounds import SafeBounds

LUT_POINTS = 1001  # 0.1 % resolution


class CurveLUT:
    """A profile curve tabulated at 0.1 % steps for O(1) evaluation."""

    def __init__(self, params: Sequence[float]) -> None:
        self.params = np.asarray(params, dtype=float)
        self.values = torque_at_phase(self.params, np.linspace(0.0, 100.0, LUT_POINTS)).tolist()

    def __call__(self, phase_pct: float) -> float:
        x = (phase_pct % 100.0) * (LUT_POINTS - 1) / 100.0
        i = int(x)
        if i >= LUT_POINTS - 1:
            return self.values[-1]
        f = x - i
        return self.values[i] * (1.0 - f) + self.values[i + 1] * f


class ActiveProfile:
    MODES = ("off", "table", "trial")

    def __init__(self, table: ProfileTable, bounds: SafeBounds, mode: str = "table") -> None:
        self._lock = threading.Lock()
        self.bounds = bounds
        self._table = table
        self._mode = mode
        self._trial: CurveLUT | None = None
        self._cache: tuple[float, CurveLUT] | None = None
        self.version = 0  # bumps on every change, for telemetry

    @property
    def mode(self) -> str:
        return self._mode

    @property
    def table(self) -> ProfileTable:
        return self._table

    @property
    def trial_params(self) -> list[float] | None:
        trial = self._trial
        return None if trial is None else [float(v) for v in trial.params]

    def set_off(self) -> None:
        with self._lock:
            self._mode, self._trial = "off", None
            self.version += 1

    def set_table(self, table: ProfileTable | None = None) -> None:
        with self._lock:
            if table is not None:
                self._table, self._cache = table, None
            self._mode, self._trial = "table", None
            self.version += 1

    def replace_table(self, table: ProfileTable) -> None:
        """New table rows; the mode stays as it is."""
        with self._lock:
            self._table, self._cache = table, None
            self.version += 1

    def set_trial(self, params: Sequence[float]) -> None:
        """Apply fixed parameters; raises ``ValueError`` (changing nothing) if unsafe."""
        arr = np.asarray(params, dtype=float)
        why = self.bounds.violations(arr)
        if why:
            raise ValueError("trial profile refused: " + "; ".join(why))
        knots(arr)
        lut = CurveLUT(arr)
        with self._lock:
            self._mode, self._trial = "trial", lut
            self.version += 1

    def curve_for(self, speed_mps: float | None) -> CurveLUT | None:
        """The curve to apply now, or None (off, or no speed yet in table mode)."""
        with self._lock:
            mode, trial, table, cache = self._mode, self._trial, self._table, self._cache
        if mode == "off":
            return None
        if mode == "trial":
            return trial
        if speed_mps is None:
            return None
        key = round(speed_mps, 2)  # re-tabulate only when the speed moves by 0.01 m/s
        if cache is None or cache[0] != key:
            cache = (key, CurveLUT(table.lookup(key)))
            with self._lock:
                if self._table is table:
                    self._cache = cache
        return cache[1]

"""Which assistance profile the loop applies: off, the speed-adaptive table, or a fixed trial.

Set from other threads (the network side), read by the control loop every tick. A fixed
trial is checked against the safe bounds before it is accepted; a refused request
changes nothing. The curve of the active parameters is tabulated once per change, so a
tick's look-up is two array reads and a linear interpolation. In table mode a new speed's
curve is tabulated a slice per tick from the tick after the change (:class:`CurveTabulation`,
``LUT_SLICES`` ticks, 5 ms at 1 kHz) while the previous speed's curve stays in use: tabulating all of it at once cost
one control tick 80-320 us at every gait event where the speed estimate moved.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

import numpy as np

from daemon.profile_curve import knots, torque_at_phase
from daemon.profile_table import ProfileTable
from daemon.safe_bounds import SafeBounds

LUT_POINTS = 1001  # 0.1 % resolution
LUT_SLICES = 4  # ticks over which a new speed's curve is tabulated


class CurveLUT:
    """A profile curve tabulated at 0.1 % steps for O(1) evaluation."""

    def __init__(self, params: Sequence[float], values: list[float] | None = None) -> None:
        """``values``: the curve already tabulated at ``LUT_POINTS`` phases (by :class:`CurveTabulation`)."""
        self.params = np.asarray(params, dtype=float)
        if values is None:
            values = torque_at_phase(self.params, np.linspace(0.0, 100.0, LUT_POINTS)).tolist()
        elif len(values) != LUT_POINTS:
            raise ValueError(f"a tabulated curve has {LUT_POINTS} points, got {len(values)}")
        self.values = values

    def __call__(self, phase_pct: float) -> float:
        x = (phase_pct % 100.0) * (LUT_POINTS - 1) / 100.0
        i = int(x)
        if i >= LUT_POINTS - 1:
            return self.values[-1]
        f = x - i
        return self.values[i] * (1.0 - f) + self.values[i + 1] * f


class CurveTabulation:
    """A :class:`CurveLUT` built over ``slices`` calls of :meth:`step`, so no one tick pays for it all."""

    def __init__(self, params: Sequence[float], slices: int = LUT_SLICES) -> None:
        self.params = np.asarray(params, dtype=float)
        self._phases = np.linspace(0.0, 100.0, LUT_POINTS)
        self._per_step = -(-LUT_POINTS // max(1, slices))
        self._values: list[float] = []

    def step(self) -> CurveLUT | None:
        """Tabulate the next slice; the finished curve once the last slice is done, else None."""
        i = len(self._values)
        self._values.extend(torque_at_phase(self.params, self._phases[i : i + self._per_step]).tolist())
        return CurveLUT(self.params, self._values) if len(self._values) == LUT_POINTS else None


class ActiveProfile:
    MODES = ("off", "table", "trial")

    def __init__(self, table: ProfileTable, bounds: SafeBounds, mode: str = "table") -> None:
        self._lock = threading.Lock()
        self.bounds = bounds
        self._table = table
        self._mode = mode
        self._trial: CurveLUT | None = None
        self._cache: tuple[float, CurveLUT] | None = None
        self._pending: tuple[float, CurveTabulation, ProfileTable] | None = None  # the control thread's own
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
        if cache is not None and cache[0] == key:
            return cache[1]
        if cache is None:  # no curve to keep meanwhile (start, or a new table): tabulate it now
            lut = CurveLUT(table.lookup(key))
        else:  # keep the present curve until the new speed's is tabulated
            lut = self._tabulate_slice(key, table)
            if lut is None:
                return cache[1]
        with self._lock:
            if self._table is table:
                self._cache = (key, lut)
        return lut

    def _tabulate_slice(self, key: float, table: ProfileTable) -> CurveLUT | None:
        """One slice of the curve at speed ``key``; the curve once its last slice is done."""
        pending = self._pending
        if pending is None or pending[0] != key or pending[2] is not table:
            # Begin on the next call: the speed moves at a gait event, whose tick is busy enough.
            self._pending = (key, CurveTabulation(table.lookup(key)), table)
            return None
        lut = pending[1].step()
        if lut is not None:
            self._pending = None
        return lut

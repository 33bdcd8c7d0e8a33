"""Which assistance profile the loop applies: off, the speed-adaptive table, or a fixed trial.

Set from other threads (the network side), read by the control loop every tick. A fixed
trial is checked against the safe bounds before it is accepted; a refused request
changes nothing. The curve is a :class:`exo_protocol.profile_curve.PhaseCurve`: in table mode a
new speed's parameters are interpolated and the curve's coefficients worked out in plain
Python floats, so the tick where the speed estimate moves pays a few microseconds and no
table of the curve is ever built.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

import numpy as np

from exo_daemon.control.profile_table import ProfileTable
from exo_protocol.profile_curve import PhaseCurve
from exo_protocol.safe_bounds import SafeBounds

#: Zero interaction torque at every phase: the controller still runs (NDOB + PD tracking 0 Nm),
#: so the exo carries its own inertia and friction: the paper's "Assist Off" (transparent) condition.
ZERO_CURVE = PhaseCurve([15.0, 0.0, 37.0, 0.0, 65.0, 0.0])


class ActiveProfile:
    """``off`` (no motor torque), ``table`` (the table at the walking speed), ``trial`` (fixed
    parameters) or ``transparent`` (zero interaction torque, :data:`ZERO_CURVE`)."""

    MODES = ("off", "table", "trial", "transparent")

    def __init__(self, table: ProfileTable, bounds: SafeBounds, mode: str = "table") -> None:
        self._lock = threading.Lock()
        self.bounds = bounds
        self._table = table
        self._mode = mode
        self._trial: PhaseCurve | None = None
        self._cache: tuple[float, PhaseCurve] | None = None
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

    def set_transparent(self) -> None:
        """Zero interaction torque: the controller runs, the wearer feels the exo as little as it can."""
        with self._lock:
            self._mode, self._trial = "transparent", None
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
        curve = PhaseCurve([float(v) for v in arr])  # raises on crossing knots
        with self._lock:
            self._mode, self._trial = "trial", curve
            self.version += 1

    def curve_for(self, speed_mps: float | None) -> PhaseCurve | None:
        """The curve to apply now, or None (off, or no speed yet in table mode)."""
        with self._lock:
            mode, trial, table, cache = self._mode, self._trial, self._table, self._cache
        if mode == "off":
            return None
        if mode == "trial":
            return trial
        if mode == "transparent":
            return ZERO_CURVE
        if speed_mps is None or not len(table):
            return None
        key = round(speed_mps, 2)  # a new curve only when the speed moves by 0.01 m/s
        if cache is not None and cache[0] == key:
            return cache[1]
        curve = PhaseCurve(table.params_at(key))
        with self._lock:
            if self._table is table:
                self._cache = (key, curve)
        return curve

"""Which assistance profile the loop applies: off, the speed-adaptive table, or a fixed trial.

Set from other threads (the network side), read by the control loop every tick. A fixed
trial is an :data:`~exo_daemon.control.profile_limits.Admitted` profile (the daemon's limits
were applied where it came in) and the table's rows were admitted as it was made, so nothing
here is checked again. The curve is a :class:`exo_protocol.profile_curve.PhaseCurve`: in table mode a
new speed's parameters are interpolated and the curve's coefficients worked out in plain
Python floats, so the tick where the speed estimate moves pays a few microseconds and no
table of the curve is ever built.
"""

from __future__ import annotations

import threading

from exo_daemon.control.profile_limits import Admitted
from exo_daemon.control.profile_table import ProfileTable
from exo_protocol.profile import Profile
from exo_protocol.profile_curve import PhaseCurve

#: Zero interaction torque at every phase: the controller still runs (NDOB + PD tracking 0 Nm),
#: so the exo carries its own inertia and friction: the paper's "Assist Off" (transparent) condition.
ZERO_CURVE = PhaseCurve(Profile(15.0, 0.0, 37.0, 0.0, 65.0, 0.0))


class ActiveProfile:
    """``off`` (no motor torque), ``table`` (the table at the walking speed), ``trial`` (fixed
    parameters) or ``transparent`` (zero interaction torque, :data:`ZERO_CURVE`)."""

    MODES = ("off", "table", "trial", "transparent")

    def __init__(self, table: ProfileTable, mode: str = "table") -> None:
        self._lock = threading.Lock()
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
    def trial(self) -> Admitted | None:
        """The trial's profile (None unless the mode is ``trial``)."""
        curve = self._trial
        return None if curve is None else Admitted(curve.params)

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

    def set_trial(self, profile: Admitted) -> None:
        """Assist with one fixed profile, whatever the speed."""
        curve = PhaseCurve(profile)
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

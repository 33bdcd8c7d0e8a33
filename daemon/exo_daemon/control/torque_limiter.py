"""The one torque limiter: every motor command passes it.

Three composable bounds, applied in order:

1. **magnitude**: ``|u| <= peak_torque`` while the I^2t budget lasts, else
   ``|u| <= continuous_torque``. The budget is ``(peak^2 - cont^2) * peak_duration_s``;
   it fills with ``(u^2 - cont^2) dt`` and drains when below continuous (a thermal model
   in the units of torque squared times seconds);
2. **rate**: ``|u|`` may rise by at most ``rate_limit * dt`` per step and fall by at most
   ``release_rate * dt`` (falling towards zero is made fast, so a fault removes torque
   within ``peak / release_rate`` s: 7.5 ms at 15 Nm and 2000 Nm/s);
3. **non-finite** input (NaN, inf) is replaced by zero, never forwarded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from exo_daemon.settings import ActuatorSettings


@dataclass
class LimiterState:
    last: float = 0.0  # Nm, the previous output
    heat: float = 0.0  # Nm^2 s, I^2t budget used
    limited: str = ""  # which bound acted on the last call ("" if none)


class TorqueLimiter:
    def __init__(
        self,
        continuous_torque: float,
        peak_torque: float,
        peak_duration_s: float,
        rate_limit_nm_s: float,
        release_rate_nm_s: float,
        dt: float,
    ) -> None:
        if not (0 < continuous_torque <= peak_torque):
            raise ValueError("need 0 < continuous_torque <= peak_torque")
        self.cont = continuous_torque
        self.peak = peak_torque
        self.budget = (peak_torque**2 - continuous_torque**2) * peak_duration_s
        self.rise = rate_limit_nm_s * dt
        self.fall = release_rate_nm_s * dt
        self.dt = dt
        self.state = LimiterState()

    @classmethod
    def from_settings(cls, actuator: ActuatorSettings, dt: float) -> TorqueLimiter:
        return cls(
            actuator.continuous_torque,
            actuator.peak_torque,
            actuator.peak_duration_s,
            actuator.rate_limit_nm_s,
            actuator.release_rate_nm_s,
            dt,
        )

    @property
    def bound(self) -> float:
        """The magnitude bound in force now (Nm)."""
        return self.peak if self.state.heat < self.budget else self.cont

    def __call__(self, u: float) -> float:
        st = self.state
        why = ""
        if not math.isfinite(u):
            u, why = 0.0, "non-finite"
        bound = self.bound
        if abs(u) > bound:
            u, why = math.copysign(bound, u), "magnitude"
        lo, hi = self._rate_window(st.last)
        if u < lo or u > hi:
            u, why = min(max(u, lo), hi), "rate"
        st.heat = min(max(st.heat + (u * u - self.cont**2) * self.dt, 0.0), self.budget * 1.5)
        st.last = u
        st.limited = why
        return u

    def _rate_window(self, last: float) -> tuple[float, float]:
        """Allowed output range after ``last``: |u| grows by ``rise`` at most, falls by ``fall``.

        Crossing zero within one step counts as growth on the other side.
        """
        sign = 1.0 if last >= 0 else -1.0
        mag = abs(last)
        away = mag + self.rise  # further from zero, same sign
        toward = mag - self.fall  # towards zero; below zero means the other side
        toward = toward if toward >= 0 else max(toward, -self.rise)
        lo, hi = sign * toward, sign * away
        return (lo, hi) if lo <= hi else (hi, lo)

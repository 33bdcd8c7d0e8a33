"""The safe region of profile parameters: where PbBO may propose, what the daemon accepts.

Validated so that knots can never cross: every ``a1`` allowed is below every ``a2``
allowed, which is below every ``a3`` allowed, inside (0, 100) %.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from exo_protocol.config_loader import ConfigError, setting
from exo_protocol.profile_curve import PARAM_NAMES, PARAM_UNITS


@dataclass(frozen=True)
class SafeBounds:
    """Per-parameter ``[low, high]``: a in % of the gait cycle, b in Nm (interaction torque)."""

    a1: list[float] = setting([3.0, 25.0], length=2, doc="% of cycle, maximum's time")
    b1: list[float] = setting([0.0, 10.0], length=2, doc="Nm, maximum torque (early stance: extension by default)")
    a2: list[float] = setting([26.0, 48.0], length=2, doc="% of cycle, inflection time")
    b2: list[float] = setting([-3.0, 5.0], length=2, doc="Nm, inflection torque")
    a3: list[float] = setting([50.0, 85.0], length=2, doc="% of cycle, minimum's time")
    b3: list[float] = setting([-15.0, -4.0], length=2, doc="Nm, minimum torque (late stance: flexion by default)")

    def validate(self) -> None:
        for name in PARAM_NAMES:
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ConfigError(name, f"expected [low, high] with low < high, got [{lo}, {hi}]")
        if not 0.0 < self.a1[0]:
            raise ConfigError("a1", f"expected a low bound > 0 %, got {self.a1[0]}")
        if not self.a3[1] < 100.0:
            raise ConfigError("a3", f"expected a high bound < 100 %, got {self.a3[1]}")
        if not self.a1[1] < self.a2[0]:
            raise ConfigError("a2", f"knots could cross: a1 high {self.a1[1]} must be below a2 low {self.a2[0]}")
        if not self.a2[1] < self.a3[0]:
            raise ConfigError("a3", f"knots could cross: a2 high {self.a2[1]} must be below a3 low {self.a3[0]}")

    def array(self) -> NDArray[np.float64]:
        """Bounds as an array of shape (6, 2) in the order a1, b1, a2, b2, a3, b3."""
        return np.array([getattr(self, n) for n in PARAM_NAMES], dtype=float)

    def violations(self, x: ArrayLike, tol: float = 1e-9) -> list[str]:
        """Human-readable reasons why ``x`` is outside the bounds (empty if inside)."""
        arr = np.asarray(x, dtype=float)
        if arr.shape != (6,) or not np.all(np.isfinite(arr)):
            return [f"expected 6 finite numbers [a1, b1, a2, b2, a3, b3], got {np.asarray(x).tolist()}"]
        out = []
        for name, unit, v, (lo, hi) in zip(PARAM_NAMES, PARAM_UNITS, arr, self.array()):
            if v < lo - tol or v > hi + tol:
                out.append(f"{name}={v:g} {unit} outside [{lo:g}, {hi:g}]")
        return out

    @classmethod
    def from_array(cls, bounds: ArrayLike) -> SafeBounds:
        arr = np.asarray(bounds, dtype=float)
        if arr.shape != (6, 2):
            raise ValueError(f"bounds must have shape (6, 2), got {arr.shape}")
        obj = cls(**{n: [float(lo), float(hi)] for n, (lo, hi) in zip(PARAM_NAMES, arr)})
        try:
            obj.validate()
        except ConfigError as err:
            raise ValueError(str(err)) from None
        return obj

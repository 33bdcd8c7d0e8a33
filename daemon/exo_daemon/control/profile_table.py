"""Per-speed profile table: speed (m/s) -> 6 parameters, linearly interpolated, clamped."""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Sequence

import numpy as np
from numpy.typing import NDArray

from exo_protocol import wire
from exo_protocol.profile_curve import knots
from exo_protocol.safe_bounds import SafeBounds


class ProfileTable:
    """An immutable table of ``(speed, params)`` rows sorted by speed.

    :meth:`lookup` interpolates each parameter linearly between the neighbouring speeds and
    holds the end rows beyond the table. Interpolating two valid profiles keeps knots
    ordered (a convex combination of increasing sequences is increasing), and every row
    must lie inside the safe bounds, so every looked-up profile is safe.
    """

    def __init__(self, rows: Iterable[tuple[float, Sequence[float]]], bounds: SafeBounds) -> None:
        """Rows of ``(speed m/s, [a1 %, b1 Nm, a2 %, b2 Nm, a3 %, b3 Nm])``; ``ValueError``
        (saying which row) for a non-finite or repeated speed, crossing knots or parameters
        outside ``bounds``. An empty table is allowed: it assists at no speed."""
        items = sorted(((float(v), np.asarray(p, dtype=float)) for v, p in rows), key=lambda item: item[0])
        speeds = [v for v, _ in items]
        bad = [v for v in speeds if not math.isfinite(v) or v <= 0]
        if bad:
            raise ValueError(f"speeds must be finite and > 0 m/s, got {bad[0]}")
        if len(set(speeds)) != len(speeds):
            raise ValueError(f"speeds must be distinct, got {speeds}")
        for v, p in items:
            try:
                knots(p)  # raises on crossing knots
            except ValueError as err:
                raise ValueError(f"profile at {v:g} m/s: {err}") from None
            why = bounds.violations(p)
            if why:
                raise wire.Refused(wire.Code.OUT_OF_BOUNDS, f"profile at {v:g} m/s is outside the safe bounds: {'; '.join(why)}")
        self.speeds = np.array(speeds, dtype=float)
        self.params = np.array([p for _, p in items], dtype=float).reshape(len(items), 6)
        self.bounds = bounds
        self._speeds = tuple(speeds)  # plain floats for params_at, the control loop's look-up
        self._rows = tuple(tuple(float(x) for x in p) for _, p in items)

    def __len__(self) -> int:
        return len(self._speeds)

    def lookup(self, speed_mps: float) -> NDArray[np.float64]:
        """Parameters at ``speed_mps``; a non-finite speed gives the slowest row (the gentlest default)."""
        return np.array(self.params_at(speed_mps))

    def params_at(self, speed_mps: float) -> tuple[float, ...]:
        """:meth:`lookup` in plain floats, without numpy (a few microseconds: the control
        loop calls it when the speed estimate moves). ``LookupError`` on an empty table."""
        speeds, rows = self._speeds, self._rows
        if not speeds:
            raise LookupError("the profile table is empty")
        if len(speeds) == 1 or not math.isfinite(speed_mps) or speed_mps <= speeds[0]:
            return rows[0]
        if speed_mps >= speeds[-1]:
            return rows[-1]
        i = bisect.bisect_right(speeds, speed_mps)
        v0, v1 = speeds[i - 1], speeds[i]
        w = (speed_mps - v0) / (v1 - v0)
        return tuple(p0 + w * (p1 - p0) for p0, p1 in zip(rows[i - 1], rows[i]))

    def rows(self) -> list[dict]:
        return [{"speed_mps": float(v), "params": [float(x) for x in p]} for v, p in zip(self.speeds, self.params)]

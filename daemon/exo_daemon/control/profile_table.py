"""Per-speed profile table: speed (m/s) -> profile, linearly interpolated, clamped."""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable

from exo_daemon.control.profile_limits import Admitted, ProfileLimits
from exo_protocol import wire
from exo_protocol.profile import Profile, TableRow


class ProfileTable:
    """An immutable table of :class:`TableRow` sorted by speed, every row admitted by ``limits``.

    :meth:`params_at` interpolates each parameter linearly between the neighbouring speeds
    and holds the end rows beyond the table. Interpolating two admitted profiles keeps the
    knots ordered (a convex combination of increasing sequences is increasing) and stays
    inside the limits (both convex), so every looked-up profile is admitted too.
    """

    def __init__(self, rows: Iterable[TableRow], limits: ProfileLimits) -> None:
        """``wire.Refused`` saying which row for a repeated speed (``bad_request``) or a
        profile beyond ``limits`` (``out_of_bounds``). An empty table is allowed: it assists at
        no speed."""
        ordered = sorted(rows, key=lambda r: r.speed_mps)
        speeds = [r.speed_mps for r in ordered]
        if len(set(speeds)) != len(speeds):
            raise wire.Refused(wire.Code.BAD_REQUEST, f"speeds must be distinct, got {speeds}")
        for r in ordered:
            limits.admit(r.params, f"profile at {r.speed_mps:g} m/s")
        self.rows: tuple[TableRow, ...] = tuple(ordered)
        self.limits = limits
        self._speeds = tuple(r.speed_mps for r in ordered)
        self._vectors = tuple(tuple(r.params) for r in ordered)  # plain floats for params_at, the control loop's look-up

    def __len__(self) -> int:
        return len(self.rows)

    def params_at(self, speed_mps: float) -> Admitted:
        """The profile at ``speed_mps`` (m/s); a non-finite speed gives the slowest row (the
        gentlest default). Plain floats, no numpy (the control loop calls it when the speed
        estimate moves). ``LookupError`` on an empty table."""
        speeds, rows = self._speeds, self.rows
        if not speeds:
            raise LookupError("the profile table is empty")
        if len(speeds) == 1 or not math.isfinite(speed_mps) or speed_mps <= speeds[0]:
            return Admitted(rows[0].params)
        if speed_mps >= speeds[-1]:
            return Admitted(rows[-1].params)
        i = bisect.bisect_right(speeds, speed_mps)
        v0, v1 = speeds[i - 1], speeds[i]
        w = (speed_mps - v0) / (v1 - v0)
        return Admitted(Profile(*(p0 + w * (p1 - p0) for p0, p1 in zip(self._vectors[i - 1], self._vectors[i]))))

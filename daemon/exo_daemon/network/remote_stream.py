"""The remote stream: what a remote panel plots, downsampled and rounded for a thin link.

The full telemetry (``exo/<id>/telemetry``: 200 samples/s of 21 columns, about 35 KiB/s) is
for the exo's own link, the laptop and the on-exo recording. A viewer across the internet
subscribes to ``exo/<id>/remote/telemetry`` instead: :data:`REMOTE_COLUMNS` only, one sample
every ``1 / rate_hz`` s of daemon time, each value rounded to what a plot can show
(:data:`DECIMALS`), sent in batches of ``batch_hz`` per second. At the defaults (25 Hz in
5 batches/s) that is about 2 KiB/s of the same JSON ``wire.Telemetry`` message, so a panel
reads either stream with the same code.
"""

from __future__ import annotations

from collections.abc import Sequence

from exo_protocol import wire

#: What the panel's plots and 3D view draw (``wire.TELEMETRY_COLUMNS`` names and units).
REMOTE_COLUMNS = ["t", "phase", "speed", "q_l", "q_r", "tau_d_l", "tau_d_r", "tau_hat_l", "tau_hat_r", "u_l", "u_r"]
#: Decimal places kept per column: 1 ms, 0.1 %, 0.01 m/s, 0.001 rad (0.06 deg), 0.01 Nm.
DECIMALS = {"t": 3, "phase": 1, "speed": 2, "q_l": 3, "q_r": 3}
TORQUE_DECIMALS = 2

_FULL = {c: i for i, c in enumerate(wire.TELEMETRY_COLUMNS)}


def _round(x: float | None, places: int) -> float | None:
    return None if x is None else round(float(x), places)


class RemoteStream:
    """Picks and rounds the remote stream's samples from full telemetry rows.

    ``rate_hz``: samples per second of daemon time (> 0). A row is taken when its time ``t``
    (s, daemon clock) has reached the next slot, so the rate does not depend on how the full
    rows are batched; a gap in the rows (a pause, dropped samples) starts the slots afresh.
    """

    def __init__(self, rate_hz: float, columns: Sequence[str] = REMOTE_COLUMNS) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        unknown = [c for c in columns if c not in _FULL]
        if unknown or "t" not in columns:
            raise ValueError(f"remote columns must include 't' and be telemetry columns; not: {unknown}")
        self.period = 1.0 / rate_hz
        self.columns = list(columns)
        self._idx = [_FULL[c] for c in self.columns]
        self._places = [DECIMALS.get(c, TORQUE_DECIMALS) for c in self.columns]
        self._next: float | None = None
        self.pending: list[list[float | None]] = []

    def offer(self, rows: Sequence[Sequence[float | None]]) -> None:
        """Take from ``rows`` (``wire.TELEMETRY_COLUMNS`` order, oldest first) the samples due."""
        t_at = _FULL["t"]
        for r in rows:
            t = r[t_at]
            if t is None:
                continue
            if self._next is None or t >= self._next + self.period or t < self._next - self.period:
                self._next = t  # first row, a gap, or the clock went back: start afresh
            if t >= self._next:
                self.pending.append([_round(r[i], p) for i, p in zip(self._idx, self._places)])
                self._next += self.period

    def take(self) -> list[list[float | None]]:
        """The samples picked since the last call (the next batch's rows)."""
        out, self.pending = self.pending, []
        return out

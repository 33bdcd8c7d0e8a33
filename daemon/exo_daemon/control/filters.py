"""Streaming Butterworth low-pass filters (scipy design, per-sample update)."""

from __future__ import annotations

from scipy.signal import butter, lfilter_zi


class LowPass:
    """Butterworth low-pass of ``order`` at ``cutoff_hz`` for a signal sampled at ``rate_hz``.

    Direct-form II transposed, one sample at a time; :meth:`reset` starts it at a steady
    value so the first samples do not ring.
    """

    def __init__(self, cutoff_hz: float, rate_hz: float, order: int = 2) -> None:
        if not 0 < cutoff_hz < rate_hz / 2:
            raise ValueError(f"cutoff {cutoff_hz} Hz must be in (0, {rate_hz / 2}) Hz")
        b, a = butter(order, cutoff_hz, fs=rate_hz)
        self.b = [float(v) for v in b]
        self.a = [float(v) for v in a]
        self._zi_unit = [float(v) for v in lfilter_zi(b, a)]
        self.z = [0.0] * (len(self.a) - 1)
        self._primed = False

    def reset(self, value: float) -> None:
        self.z = [value * v for v in self._zi_unit]
        self._primed = True

    def shift(self, offset: float) -> None:
        """Add ``offset`` to the filter's past as if it had always been there (a linear filter: exact)."""
        if self._primed:
            self.z = [z + offset * v for z, v in zip(self.z, self._zi_unit)]

    def __call__(self, x: float) -> float:
        if not self._primed:
            self.reset(x)
        b, a, z = self.b, self.a, self.z
        y = b[0] * x + z[0]
        n = len(z)
        for i in range(n - 1):
            z[i] = b[i + 1] * x + z[i + 1] - a[i + 1] * y
        z[n - 1] = b[n] * x - a[n] * y
        return y

"""Streaming Butterworth low-pass filters: the design (bilinear transform) and a per-sample update."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def butterworth_lowpass(order: int, cutoff_hz: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Digital Butterworth low-pass ``(b, a)``, coefficients of ``z^-i``, ``a[0] = 1``, unit gain at DC.

    * Analog prototype (cutoff 1 rad/s), ``N = order`` poles on the left half of the unit circle:
      ``p_k = exp(j pi (2k + N + 1) / (2N))``, ``k = 0 .. N-1``, no zeros.
    * Prewarping, so that the digital filter's -3 dB point is at ``cutoff_hz`` exactly:
      ``Wc = 2 fs tan(pi fc / fs)`` (rad/s), analog poles ``s_k = Wc p_k``.
    * Bilinear transform ``s = 2 fs (z - 1) / (z + 1)``: digital poles
      ``z_k = (2 fs + s_k) / (2 fs - s_k)``, and the N zeros at infinity go to ``z = -1``.
    * ``a`` is ``prod_k (1 - z_k z^-1)``, multiplied out as real factors (a conjugate pair
      gives ``1 - 2 Re(z_k) z^-1 + |z_k|^2 z^-2``); ``b = g C(N, i)`` (``(1 + z^-1)^N``) with
      ``g = prod_k (1 - z_k) / 2^N`` so that ``H(1) = sum(b) / sum(a) = 1``. ``1 - z_k`` is
      computed as ``-2 s_k / (2 fs - s_k)``: near DC, ``z_k`` is close to 1.

    ``cutoff_hz`` must lie in ``(0, rate_hz / 2)``.
    """
    if isinstance(order, bool) or not isinstance(order, int | np.integer) or order < 1:
        raise ValueError(f"filter order must be an integer >= 1, got {order!r}")
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"sampling rate must be finite and > 0 Hz, got {rate_hz}")
    if not 0 < cutoff_hz < rate_hz / 2:
        raise ValueError(f"cutoff {cutoff_hz} Hz must be in (0, {rate_hz / 2}) Hz")
    n = int(order)
    k = np.arange(n)
    prototype = np.exp(1j * np.pi * (2 * k + n + 1) / (2 * n))
    two_fs = 2.0 * rate_hz
    s = two_fs * math.tan(math.pi * cutoff_hz / rate_hz) * prototype
    z = (two_fs + s) / (two_fs - s)
    one_minus_z = -2.0 * s / (two_fs - s)

    a = np.array([1.0])
    for zk in z[2 * k < n - 1]:  # the poles in the upper half plane: one of each conjugate pair
        a = np.convolve(a, [1.0, -2.0 * zk.real, zk.real**2 + zk.imag**2])
    if n % 2:
        a = np.convolve(a, [1.0, -z[n // 2].real])  # the real pole, p = -1
    gain = float(np.prod(one_minus_z).real) / 2.0**n
    b = gain * np.array([math.comb(n, i) for i in range(n + 1)], dtype=float)
    return b, a


def steady_state(b: Sequence[float] | np.ndarray, a: Sequence[float] | np.ndarray) -> np.ndarray:
    """State of the direct-form II transposed filter ``(b, a)`` after a unit step has settled.

    The update (``a[0] = 1``, ``n = len(a) - 1``, ``len(b) == len(a)``) is
    ``y = b0 x + z0``, ``z_i <- b_{i+1} x + z_{i+1} - a_{i+1} y`` (``z_n = 0``). With ``x = 1``
    held, the output settles at the DC gain ``G = sum(b) / sum(a)`` and the state stops moving,
    so ``z_i = sum_{j=i+1..n} (b_j - G a_j)``. Starting from ``c`` times this state, an input held
    at ``c`` gives ``G c`` from the first sample on. ``a`` must not have a pole at DC
    (``sum(a) != 0``).
    """
    bb = np.asarray(b, dtype=float)
    aa = np.asarray(a, dtype=float)
    if aa.ndim != 1 or bb.shape != aa.shape or aa.size < 2:
        raise ValueError("b and a must be 1-D of the same length >= 2")
    if aa[0] == 0:
        raise ValueError("a[0] must not be 0")
    bb, aa = bb / aa[0], aa / aa[0]
    den = math.fsum(aa)
    if den == 0:
        raise ValueError("the filter has a pole at DC: no steady state")
    dc_gain = math.fsum(bb) / den
    terms = bb[1:] - dc_gain * aa[1:]
    return np.array([math.fsum(terms[i:]) for i in range(terms.size)])


class LowPass:
    """Butterworth low-pass of ``order`` at ``cutoff_hz`` for a signal sampled at ``rate_hz``.

    Direct-form II transposed, one sample at a time; :meth:`reset` starts it at a steady
    value so the first samples do not ring.
    """

    def __init__(self, cutoff_hz: float, rate_hz: float, order: int = 2) -> None:
        b, a = butterworth_lowpass(order, cutoff_hz, rate_hz)
        self.b = [float(v) for v in b]
        self.a = [float(v) for v in a]
        self._zi_unit = [float(v) for v in steady_state(b, a)]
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

"""One stride of samples as a Fourier series in gait phase: the piece the stride model and the learning share.

A stride is the span between two gait events, sampled uniformly in time, so an FFT of its
samples gives the series ``x(th) = Re(sum_{h=0..H} c_h z^h)``, ``z = exp(i th)``,
``th = 2 pi (t - t_event) / T``, with ``c_0`` the mean and ``c_h = a_h - i b_h`` for
``x = a_h cos h th + b_h sin h th``. Pure maths apart from a preallocated buffer.
"""

from __future__ import annotations

import math

import numpy as np


class StrideSamples:
    """The samples of one quantity over the current stride, in a buffer sized for the longest one."""

    def __init__(self, dt: float, max_cycle_s: float) -> None:
        self._buf = np.zeros(int(math.ceil(max_cycle_s / dt)) + 4)
        self._n = 0
        self._usable = False  # no stride start seen yet, an overflow, or invalidated

    def add(self, x: float) -> None:
        if self._n < self._buf.size:
            self._buf[self._n] = x
            self._n += 1
        else:
            self._usable = False

    def invalidate(self) -> None:
        """The current stride's samples must not be used (a gap in them)."""
        self._usable = False

    @property
    def usable(self) -> bool:
        return self._usable

    def coefficients(self, harmonics: int) -> list[complex] | None:
        """``c_0 .. c_H`` of the stride just ended, or None if its samples are unusable or too few."""
        n = self._n
        if not self._usable or n < 4 * harmonics:
            return None
        spec = np.fft.rfft(self._buf[:n])[: harmonics + 1].tolist()
        return [complex(spec[0].real / n)] + [(2.0 / n) * c for c in spec[1:]]

    def restart(self) -> None:
        """A gait event: the next samples are a new stride."""
        self._n = 0
        self._usable = True


def series(coef: list[complex], th: float, power: int = 0) -> complex:
    """``sum_h h^power c_h exp(i h th)``: the series (power 0) or, up to ``i^power``, its derivatives in ``th``."""
    z1 = complex(math.cos(th), math.sin(th))
    z = 1.0 + 0j
    acc = 0j
    for h, c in enumerate(coef):
        acc += h**power * c * z
        z *= z1
    return acc

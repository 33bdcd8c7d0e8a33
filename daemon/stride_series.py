"""One stride of samples as a Fourier series in gait phase: the piece the stride model and the learning share.

A stride is the span between two gait events, sampled uniformly in time, so an FFT of its
samples gives the series ``x(th) = Re(sum_{h=0..H} c_h z^h)``, ``z = exp(i th)``,
``th = 2 pi (t - t_event) / T``, with ``c_0`` the mean and ``c_h = a_h - i b_h`` for
``x = a_h cos h th + b_h sin h th``. Pure maths apart from a preallocated buffer.
"""

from __future__ import annotations

import functools
import math

import numpy as np

FIT_POINTS = 256  # phases a stride is resampled to before its harmonics are taken (>> 2 x harmonics)


class StrideSamples:
    """The samples of one quantity over the current stride, in buffers sized for the longest one.

    Two buffers: :meth:`restart` sets the stride just ended aside and starts the next in the
    other, so its spectrum (:meth:`ended_coefficients`) can be computed a tick or two later,
    after the tick's motor commands are out, while the new stride's samples keep coming.
    """

    def __init__(self, dt: float, max_cycle_s: float) -> None:
        size = int(math.ceil(max_cycle_s / dt)) + 4
        self._bufs = (np.zeros(size), np.zeros(size))
        self._buf = self._bufs[0]
        self._n = 0
        self._usable = False  # no stride start seen yet, an overflow, or invalidated
        self._ended: tuple[np.ndarray, int] | None = None  # the stride set aside by restart()
        self._index = np.arange(size, dtype=float)
        self._grid = np.arange(FIT_POINTS, dtype=float)

    def add(self, x: float) -> None:
        if self._n < self._buf.size:
            self._buf[self._n] = x
            self._n += 1
        else:
            self._usable = False

    def invalidate(self) -> None:
        """The current stride's samples must not be used (a gap in them); nor the one set aside."""
        self._usable = False
        self._ended = None

    @property
    def usable(self) -> bool:
        return self._usable

    def restart(self) -> None:
        """A gait event: the stride just ended is set aside, the next samples are a new stride."""
        self._ended = (self._buf, self._n) if self._usable else None
        self._buf = self._bufs[1] if self._buf is self._bufs[0] else self._bufs[0]
        self._n = 0
        self._usable = True

    def ended_coefficients(self, harmonics: int) -> list[complex] | None:
        """``c_0 .. c_H`` of the stride set aside by the last :meth:`restart` (once; None if
        it was unusable or too short)."""
        ended, self._ended = self._ended, None
        if ended is None or ended[1] < 4 * harmonics:
            return None
        buf, n = ended
        # Resampled to FIT_POINTS phases (linear interpolation, periodic), then the first bins
        # of their DFT in one product with a fixed basis: four numpy calls for any stride
        # length. An FFT of the raw samples cost 90 us to over 1 ms inside one control tick
        # for the many lengths that are prime or new to its plan cache. Interpolating 1 ms
        # samples of a gait signal changes the first harmonics by far less than its noise.
        y = np.interp(self._grid * (n / FIT_POINTS), self._index[:n], buf[:n], period=n)
        spec = (_basis(harmonics) @ y).tolist()
        return [complex(spec[0].real / FIT_POINTS)] + [(2.0 / FIT_POINTS) * c for c in spec[1:]]


@functools.cache
def _basis(harmonics: int) -> np.ndarray:
    """``exp(-2 pi i h j / FIT_POINTS)`` for h = 0..harmonics (rows) and j (columns)."""
    j = np.arange(FIT_POINTS)
    return np.exp(-2j * np.pi * np.outer(np.arange(harmonics + 1), j) / FIT_POINTS)


def series(coef: list[complex], th: float, power: int = 0) -> complex:
    """``sum_h h^power c_h exp(i h th)``: the series (power 0) or, up to ``i^power``, its derivatives in ``th``."""
    z1 = complex(math.cos(th), math.sin(th))
    z = 1.0 + 0j
    acc = 0j
    for h, c in enumerate(coef):
        acc += h**power * c * z
        z *= z1
    return acc

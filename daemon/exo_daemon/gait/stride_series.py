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

#: A stride set aside: its sample buffer and the number of samples in it.
Stride = tuple[np.ndarray, int]
#: A precomputed spectrum: of which stride, at how many harmonics, ``c_0 .. c_H`` (None: too short).
Spectrum = tuple[Stride, int, list[complex] | None]


class DeferredFit:
    """A per-stride fit that a gait event only schedules; ``update(now)``, called by the loop
    after the tick's commands are sent, does the work. Subclasses set ``_pending``,
    ``_samples`` (the :class:`StrideSamples` fitted) and ``h`` (harmonics).

    The numpy part of the fit (the stride's spectrum) may be done beforehand in another
    thread: :meth:`precompute` there, then ``update`` in the control thread takes it, and
    is a few microseconds of plain Python (see :class:`exo_daemon.gait.fit_worker.FitWorker`).
    """

    _pending: object = None
    _samples: StrideSamples
    h: int

    @property
    def pending(self) -> bool:
        """A stride waits for ``update``."""
        return self._pending is not None

    @property
    def pending_stride(self) -> object:
        """What identifies the stride waiting for ``update`` (a new object at every event), or None."""
        return self._pending

    @property
    def spectrum_ready(self) -> bool:
        """``update`` would not have to compute a spectrum (none is set aside, or it is precomputed)."""
        return self._samples.spectrum_ready(self.h)

    def precompute(self) -> None:
        """The spectrum of the stride set aside, computed now for ``update``; safe to call
        from another thread while the control thread adds samples of the next stride."""
        self._samples.precompute(self.h)

    def update(self, now: float) -> None:
        """Take the stride set aside at the last event as the model, from ``now`` (s)."""
        raise NotImplementedError


def _precomputed_for(pre: Spectrum | None, ended: Stride, harmonics: int) -> bool:
    """``pre`` (a :meth:`StrideSamples.precompute` result) is the spectrum of ``ended`` at ``harmonics``."""
    return pre is not None and pre[0] is ended and pre[1] == harmonics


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
        self._started: float | None = None  # s, the gait event that began the current stride
        self._ended: Stride | None = None  # the stride set aside by restart()
        self._spec: Spectrum | None = None
        self._index = np.arange(size, dtype=float)
        self._grid = np.arange(FIT_POINTS, dtype=float)

    def add(self, x: float) -> None:
        if self._n < self._buf.size - 1:
            self._buf[self._n] = x
            self._n += 1
        else:
            self._usable = False

    def invalidate(self) -> None:
        """The current stride's samples must not be used (a gap in them); nor the one set aside."""
        self._usable = False
        self._ended = None

    def drop_ended(self) -> None:
        """Forget the stride set aside by the last :meth:`restart` (it is not to be fitted)."""
        self._ended = None

    @property
    def usable(self) -> bool:
        return self._usable

    def restart(self, t: float | None = None) -> float | None:
        """A gait event at ``t`` (s): the stride just ended is set aside, the next samples are
        a new stride. Returns when the stride just ended began (the previous event's ``t``;
        None at the first)."""
        self._ended = (self._buf, self._n) if self._usable else None
        self._buf = self._bufs[1] if self._buf is self._bufs[0] else self._bufs[0]
        self._n = 0
        self._usable = True
        start, self._started = self._started, t
        return start

    def ended_coefficients(self, harmonics: int) -> list[complex] | None:
        """``c_0 .. c_H`` of the stride set aside by the last :meth:`restart` (once; None if
        it was unusable or too short); taken from :meth:`precompute` if that ran for it."""
        ended, self._ended = self._ended, None
        pre, self._spec = self._spec, None
        if ended is None:
            return None
        if pre is not None and _precomputed_for(pre, ended, harmonics):
            return pre[2]
        return self._coefficients(ended, harmonics)

    def precompute(self, harmonics: int) -> None:
        """Compute the spectrum of the stride set aside now (any thread), for
        :meth:`ended_coefficients`. A stride set aside meanwhile makes the result unused."""
        ended = self._ended
        if ended is not None:
            self._spec = (ended, harmonics, self._coefficients(ended, harmonics))

    def spectrum_ready(self, harmonics: int) -> bool:
        """Nothing is set aside, or its spectrum has been precomputed."""
        ended = self._ended
        return ended is None or _precomputed_for(self._spec, ended, harmonics)

    def _coefficients(self, ended: Stride, harmonics: int) -> list[complex] | None:
        buf, n = ended
        if n < 4 * harmonics:
            return None
        # Resampled to FIT_POINTS phases (linear interpolation, periodic), then the first bins
        # of their DFT in one product with a fixed basis: four numpy calls for any stride
        # length. An FFT of the raw samples is slow for the many lengths that are prime or new
        # to its plan cache. Interpolating 1 ms samples of a gait signal changes the first
        # harmonics by far less than its noise.
        buf[n] = buf[0]  # one period: the stride's end joins its start (add() keeps this slot free)
        y = np.interp(self._grid * (n / FIT_POINTS), self._index[: n + 1], buf[: n + 1])
        # Elementwise product and sum, not a matrix product: BLAS may hand even this small a
        # product to its worker threads on another core, and waking them costs more than it.
        cs = (_basis(harmonics) * y).sum(axis=1).tolist()  # sum y cos(h th), then sum y sin(h th)
        k = 2.0 / FIT_POINTS
        return [complex(cs[0] / FIT_POINTS)] + [complex(k * cs[h], -k * cs[harmonics + h]) for h in range(1, harmonics + 1)]


@functools.cache
def _basis(harmonics: int) -> np.ndarray:
    """Rows ``cos(h th_j)`` for h = 0..H, then ``sin(h th_j)`` for h = 1..H; ``th_j = 2 pi j / FIT_POINTS``."""
    th = 2.0 * np.pi * np.arange(FIT_POINTS) / FIT_POINTS
    h = np.arange(harmonics + 1)[:, None]
    return np.vstack([np.cos(h * th), np.sin(h[1:] * th)])


def series(coef: list[complex], th: float, power: int = 0) -> complex:
    """``sum_h h^power c_h exp(i h th)``: the series (power 0) or, up to ``i^power``, its derivatives in ``th``."""
    z1 = complex(math.cos(th), math.sin(th))
    z = 1.0 + 0j
    acc = 0j
    for h, c in enumerate(coef):
        acc += h**power * c * z
        z *= z1
    return acc

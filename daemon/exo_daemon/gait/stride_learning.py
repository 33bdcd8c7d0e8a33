"""Stride-to-stride learning of the torque error that repeats with gait phase (iterative learning control).

With the stride model's acceleration fed forward, what is left of the interaction-torque
error is mostly the same at the same phase of every stride (the loop's delay against the
profile's steep flanks; the strap's response). So after each stride the error
``e = tau_d - tau_hat`` of that stride (``tau_hat`` the learning's observer's estimate,
``control.learning_observer``), uniformly sampled between two gait events, is
decomposed by an FFT into its mean and first ``harmonics`` harmonics, and a correction
series learns it:

``c_h <- c_h + gain * e_h * exp(i h 2 pi delay / T)``, added to the command as
``u_learned(th) = Re(sum_h c_h z^h)``, ``z = exp(i th)``, ``th = 2 pi (t - t_event) / T``.

The phase advance ``delay_s`` is how much later a command shows in the estimate (one reply
tick plus the observer); a low ``harmonics`` keeps the learning far below the strap's
resonance, where the loop's phase is known. The correction is bounded by ``limit_nm``
(it still passes the torque limiter) and is forgotten whenever assistance stops, the
profile changes or a stride is implausible; an irregular stride (a curb, a stumble) is not
learned from, the correction is kept. ``gain: 0`` switches it off.
"""

from __future__ import annotations

import cmath
import math

from exo_daemon.gait.stride_series import DeferredFit, StrideSamples, series


class StrideErrorLearning(DeferredFit):
    def __init__(
        self, dt: float, max_cycle_s: float, harmonics: int = 8, gain: float = 0.5, delay_s: float = 0.003, limit_nm: float = 1.5
    ) -> None:
        if not (dt > 0 and max_cycle_s > 0 and harmonics >= 1 and 0 <= gain <= 1 and delay_s >= 0 and limit_nm >= 0):
            raise ValueError("need dt, max_cycle_s > 0, harmonics >= 1, 0 <= gain <= 1, delay_s >= 0, limit_nm >= 0")
        self.h = harmonics
        self.gain = gain
        self.delay = delay_s
        self.limit = limit_nm
        self._samples = StrideSamples(dt, max_cycle_s)
        self.coef = [0j] * (harmonics + 1)  # c_0 (real mean) .. c_H (exo_daemon.gait.stride_series)
        self.period: float | None = None
        self.t_event: float | None = None
        self.strides_learned = 0
        self._pending: tuple[float, float] | None = None  # (start, end) of a stride awaiting update()

    @property
    def enabled(self) -> bool:
        return self.gain > 0

    def reset(self) -> None:
        """Forget the correction (assistance stopped, a new profile, an implausible stride).

        Cheap when there is nothing to forget: the loop calls it on every tick it does not learn.
        """
        if not (self.strides_learned or self._samples.usable or self._pending is not None):
            return
        self.coef = [0j] * (self.h + 1)
        self._samples.invalidate()
        self.strides_learned = 0
        self._pending = None

    def add(self, error_nm: float) -> None:
        """The torque error (Nm) of one tick of the current stride."""
        self._samples.add(error_nm)

    def stride_event(self, t: float, complete: bool, usable: bool = True) -> None:
        """A gait event at ``t``; ``complete``: the stride that ended was a plausible cycle;
        ``usable``: it was regular enough to learn from (else it is skipped, the correction kept).

        Only sets the stride aside; :meth:`update` (after the tick's commands) learns from it.
        """
        if not complete:
            self.reset()
            self.t_event = t
            self._samples.restart(t)
            return
        if not usable:
            self._samples.restart(t)
            self._samples.drop_ended()
            self._pending = None
            self.t_event = t
            return
        start = self._samples.restart(t)
        self._pending = (start, t) if self.enabled and start is not None else None
        if self._pending is None:
            self.t_event = t

    def update(self, now: float) -> None:
        """Learn from the stride set aside at the last event (nothing if none or reset since)."""
        if self._pending is None:
            return
        (start, t), self._pending = self._pending, None
        spec = self._samples.ended_coefficients(self.h)
        if spec is not None:
            period = t - start
            adv = 2.0 * math.pi * self.delay / period
            new = [self.coef[0] + self.gain * spec[0].real]
            for h in range(1, self.h + 1):
                new.append(self.coef[h] + self.gain * spec[h] * cmath.exp(1j * h * adv))
            # Bound the correction's peak (sum of magnitudes bounds the series everywhere).
            peak = abs(new[0]) + sum(abs(c) for c in new[1:])
            if peak > self.limit > 0:
                new = [c * (self.limit / peak) for c in new]
            self.coef = new if self.limit > 0 else [0j] * (self.h + 1)
            self.period = period
            self.strides_learned += 1
        self.t_event = t

    def value(self, t: float) -> float:
        """The learned feed-forward (Nm) at ``t``; 0 before the first learned stride."""
        if not self.strides_learned or self.period is None or self.t_event is None:
            return 0.0
        return series(self.coef, 2.0 * math.pi * (t - self.t_event) / self.period).real

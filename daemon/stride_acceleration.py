"""Hip acceleration predicted from the previous stride: a Fourier series of the joint angle in gait phase.

Why: the law's ``M qddot`` term cancels the link's own inertia, which is otherwise
seen as interaction-torque error (about ``M qddot / (1 + Kp)``: 0.07-0.13 Nm RMS at 0.6-1.4
m/s on the simulated exo). Differentiating the encoder twice gives that acceleration
either noisy or, filtered, ~15 ms late. Walking repeats itself, so instead the angle of
the last complete stride (between two gait events, uniformly sampled in time) is
decomposed by an FFT into its first ``harmonics`` harmonics, and the acceleration now is
the analytic second derivative of that series at the present phase:

``q(th) = a0 + sum_h (a_h cos h th + b_h sin h th)``, ``th = 2 pi (t + lead - t_event) / T``,
``qddot = -(2 pi / T)^2 sum_h h^2 (a_h cos h th + b_h sin h th)`` (rad/s^2).

``lead_s`` evaluates the series slightly ahead: the reply that carries the angle is one
tick old and the command acts over the next tick. Successive strides are blended with
weight ``blend`` on the newest. No model (0 rad/s^2) until a first stride is complete or
after an implausible one. Pure maths apart from a preallocated sample buffer.
"""

from __future__ import annotations

import math

import numpy as np


class StrideAccelerationModel:
    def __init__(self, dt: float, max_cycle_s: float, harmonics: int = 6, lead_s: float = 0.002, blend: float = 1.0) -> None:
        if not (dt > 0 and max_cycle_s > 0 and harmonics >= 1 and 0 < blend <= 1):
            raise ValueError(f"need dt, max_cycle_s > 0, harmonics >= 1, 0 < blend <= 1; got {dt}, {max_cycle_s}, {harmonics}, {blend}")
        self.dt = dt
        self.h = harmonics
        self.lead = lead_s
        self.blend = blend
        self._buf = np.zeros(int(math.ceil(max_cycle_s / dt)) + 4)
        self._n = 0
        self._overflow = False
        self.coef: np.ndarray | None = None  # complex: a_h - i b_h for h = 1..H
        self.period: float | None = None  # s, of the stride the series came from
        self.t_event: float | None = None  # s, start of the current stride
        self._coef_list: list[complex] = []
        self.velocity_jump = 0.0

    def add(self, q: float) -> None:
        """One angle sample (rad) of the current stride."""
        if self._n < self._buf.size:
            self._buf[self._n] = q
            self._n += 1
        else:
            self._overflow = True

    def stride_event(self, t: float, complete: bool) -> None:
        """A gait event at ``t``; ``complete``: the stride that just ended was a plausible cycle."""
        n = self._n
        before = self.velocity(t)
        if complete and not self._overflow and n >= 4 * self.h and self.t_event is not None:
            spec = np.fft.rfft(self._buf[:n])[1 : self.h + 1] * (2.0 / n)
            new_period = t - self.t_event
            if self.coef is None or self.blend >= 1.0:
                self.coef, self.period = spec, new_period
            else:
                w = self.blend
                self.coef = w * spec + (1.0 - w) * self.coef
                self.period = w * new_period + (1.0 - w) * self.period
            self._coef_list = self.coef.tolist()
        elif not complete:
            self.coef, self.period = None, None
        self.t_event = t
        self._n = 0
        self._overflow = False
        self.velocity_jump += self.velocity(t) - before

    def take_velocity_jump(self) -> float:
        """How much :meth:`velocity` jumped at stride events since the last call (rad/s)."""
        j, self.velocity_jump = self.velocity_jump, 0.0
        return j

    @property
    def ready(self) -> bool:
        return self.coef is not None and self.t_event is not None

    def _series(self, t: float, power: int) -> float:
        """``sum_h h^power c_h z^h`` at ``t`` (complex)."""
        th = 2.0 * math.pi * (t - self.t_event) / self.period
        z1 = complex(math.cos(th), math.sin(th))
        z = z1
        acc = 0j
        for h, c in enumerate(self._coef_list, start=1):
            acc += h**power * c * z
            z *= z1
        return acc

    def acceleration(self, t: float) -> float:
        """Predicted hip acceleration (rad/s^2) at ``t + lead_s``, 0 without a model."""
        if not self.ready:
            return 0.0
        w = 2.0 * math.pi / self.period
        # Re(c z^h) = a_h cos h th + b_h sin h th with c = a_h - i b_h; d^2/dth^2 brings -h^2
        return -w * w * self._series(t + self.lead, 2).real

    def velocity(self, t: float) -> float:
        """The stride model's hip velocity (rad/s) at ``t`` (no lead), 0 without a model."""
        if not self.ready:
            return 0.0
        # d/dth of Re(c z^h) = Re(i h c z^h) = -h Im(c z^h)
        return -(2.0 * math.pi / self.period) * self._series(t, 1).imag

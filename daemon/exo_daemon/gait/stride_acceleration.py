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
after an implausible one; an irregular stride (a curb, a stumble: ``usable=False``) is not
fitted, the previous series goes on from its event. The fit (:meth:`StrideAccelerationModel.update`) runs after the
tick's commands are sent, a tick or so after the event, until then the previous stride's
series goes on (it is periodic). The DFT and the series are :mod:`exo_daemon.gait.stride_series`.
"""

from __future__ import annotations

import math

from exo_daemon.gait.stride_series import DeferredFit, StrideSamples, series


class StrideAccelerationModel(DeferredFit):
    def __init__(self, dt: float, max_cycle_s: float, harmonics: int = 6, lead_s: float = 0.002, blend: float = 1.0) -> None:
        if not (dt > 0 and max_cycle_s > 0 and harmonics >= 1 and 0 < blend <= 1):
            raise ValueError(f"need dt, max_cycle_s > 0, harmonics >= 1, 0 < blend <= 1; got {dt}, {max_cycle_s}, {harmonics}, {blend}")
        self.dt = dt
        self.h = harmonics
        self.lead = lead_s
        self.blend = blend
        self._samples = StrideSamples(dt, max_cycle_s)
        self.coef: list[complex] | None = None  # c_0 .. c_H of the angle (exo_daemon.gait.stride_series)
        self.period: float | None = None  # s, of the stride the series came from
        self.t_event: float | None = None  # s, start of the current stride
        self.velocity_jump = 0.0
        self._pending: tuple[float | None, float, bool, bool] | None = None  # (stride start, end, complete, usable) awaiting update()

    def add(self, q: float) -> None:
        """One angle sample (rad) of the current stride."""
        self._samples.add(q)

    def stride_event(self, t: float, complete: bool, usable: bool = True) -> None:
        """A gait event at ``t``; ``complete``: the stride that just ended was a plausible cycle;
        ``usable``: it was regular enough to be the model of the next (else the model is kept).

        Only sets the stride aside; :meth:`update` (after the tick's commands) fits it.
        """
        start = self._samples.restart(t)
        if complete and not usable:
            self._samples.drop_ended()
        self._pending = (start, t, complete, usable)

    @property
    def spectrum_ready(self) -> bool:
        p = self._pending
        return p is None or not p[2] or not p[3] or super().spectrum_ready  # an implausible or irregular stride is not fitted

    def update(self, now: float) -> None:
        """Fit the stride set aside at the last event and take it as the model (from ``now``)."""
        if self._pending is None:
            return
        start, t, complete, usable = self._pending
        self._pending = None
        before = self.velocity(now)
        spec = self._samples.ended_coefficients(self.h) if complete and usable else None
        if spec is not None and start is not None:
            new_period = t - start
            if self.coef is None or self.blend >= 1.0:
                self.coef, self.period = spec, new_period
            else:
                w = self.blend
                self.coef = [w * c + (1.0 - w) * old for c, old in zip(spec, self.coef)]
                self.period = w * new_period + (1.0 - w) * (self.period or new_period)
        elif not complete:
            self.coef, self.period = None, None  # an irregular stride keeps the model it had
        self.t_event = t
        self.velocity_jump += self.velocity(now) - before

    def take_velocity_jump(self) -> float:
        """How much :meth:`velocity` jumped at stride events since the last call (rad/s)."""
        j, self.velocity_jump = self.velocity_jump, 0.0
        return j

    @property
    def ready(self) -> bool:
        return self.coef is not None and self.t_event is not None and self.period is not None

    def _model(self) -> tuple[list[complex], float, float] | None:
        """``(coefficients, period s, event time s)`` of the model, or None without one."""
        if self.coef is None or self.t_event is None or self.period is None:
            return None
        return self.coef, self.period, self.t_event

    def acceleration(self, t: float) -> float:
        """Predicted hip acceleration (rad/s^2) at ``t + lead_s``, 0 without a model."""
        model = self._model()
        if model is None:
            return 0.0
        coef, period, t_event = model
        w = 2.0 * math.pi / period
        # Re(c z^h) = a_h cos h th + b_h sin h th with c = a_h - i b_h; d^2/dth^2 brings -h^2
        return -w * w * series(coef, w * (t + self.lead - t_event), 2).real

    def velocity(self, t: float) -> float:
        """The stride model's hip velocity (rad/s) at ``t`` (no lead), 0 without a model."""
        model = self._model()
        if model is None:
            return 0.0
        coef, period, t_event = model
        w = 2.0 * math.pi / period
        # d/dth of Re(c z^h) = Re(i h c z^h) = -h Im(c z^h)
        return -w * series(coef, w * (t - t_event), 1).imag

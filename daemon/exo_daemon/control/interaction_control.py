"""Low-level interaction-torque control of one hip joint: filters -> NDOB -> PD -> limiter.

The law (paper eq. 29) is ``u = Kp e + Kd edot + M qddot + C qdot + G(q) + tau_d`` with
``e = tau_d - tau_hat`` from the NDOB. Our default, measured on the simulated exo (README,
``exo bench control``), keeps that structure and changes where two signals come from:

* ``M qddot``: from the stride model (:mod:`exo_daemon.gait.stride_acceleration`, the previous
  stride's angle as a Fourier series in phase, differentiated analytically), not from the
  twice-differentiated encoder, which is either noisy or, filtered, ~15 ms late
  (``acceleration_feedforward: stride``; the paper's ``encoder`` stays available). Left out,
  the link's inertia alone is ``M qddot / (1 + Kp)`` of error: 0.07-0.13 Nm RMS.
* the NDOB's velocity: the stride model's velocity plus an 8 Hz low-pass of what the motor
  reports beyond it (``ndob_velocity: stride``), instead of the noisy motor velocity, whose
  differentiation inside the observer was ~0.05 Nm of broadband noise in the estimate.
* plus a stride-to-stride learned correction of the error that repeats with phase
  (:mod:`exo_daemon.gait.stride_learning`, ``learning_gain: 0.5``; 0 turns it off). The error
  it learns is ``tau_d`` minus a second, fast NDOB's estimate fed with the measured motor
  velocity (``learning_observer: motor_velocity``, ``learning_ndob_x: 0.03``): noisy, which the
  stride's Fourier projection averages out, but not biased by the stride model the control's
  own estimate shares. Learning from the control's estimate (``learning_observer: control``)
  brings that estimate to the desired torque and takes the true torque away from it
  (1.4 m/s on the simulated treadmill: the estimate 0.019 Nm from the desired torque, the true
  torque 0.074; learning from the motor velocity's observer: 0.042 and 0.054;
  ``docs/decisions/outdoor-walks.md``).

Gains: ``kp: 1`` (the paper's 0.5 tracks worse; 1.5 and above ring with the strap's
resonance), ``kd: 0``, ``ndob_x: 0.07`` (the paper's 0.3 lags 4.7 ms, 0.07 1.1 ms). The paper's literal
form is ``kp: 0.5, kd: 0.005, ndob_x: 0.3, acceleration_feedforward: encoder,
ndob_velocity: measured, learning_gain: 0``.

Sign convention: positive torque and angle are hip flexion; ``tau_int`` is the torque the
exo applies to the thigh.
"""

from __future__ import annotations

import math

from exo_daemon.control.filters import LowPass
from exo_daemon.control.ndob import NDOB
from exo_daemon.control.torque_limiter import TorqueLimiter
from exo_daemon.settings import ActuatorSettings, ControlSettings, DynamicsSettings


class LegController:
    """One hip joint's controller; ``dt`` is the control period (s)."""

    def __init__(self, control: ControlSettings, dynamics: DynamicsSettings, actuator: ActuatorSettings, dt: float) -> None:
        c, d = control, dynamics
        rate = 1.0 / dt
        self.dt = dt
        self.kp, self.kd = c.kp, c.kd
        self.m, self.c_visc, self.g = d.inertia, d.damping, d.gravity
        self.f_q = LowPass(c.angle_cutoff_hz, rate, c.filter_order)
        self.f_qd = LowPass(c.velocity_cutoff_hz, rate, c.filter_order)
        self.f_qdd = LowPass(c.acceleration_cutoff_hz, rate, c.filter_order)
        self.f_edot = LowPass(c.error_rate_cutoff_hz, rate, c.filter_order)
        self.ndob = NDOB(d.inertia, c.ndob_x, dt)
        # The learning's error comes from its own observer on the measured velocity: the control's
        # estimate shares the stride model's mistakes, so learning from it tracks the estimate, not the torque.
        own = c.learning_gain > 0 and c.learning_observer == "motor_velocity"
        self.learning_ndob = NDOB(d.inertia, c.learning_ndob_x, dt) if own else None
        self.limiter = TorqueLimiter.from_settings(actuator, dt)
        self.kt_n = actuator.torque_constant * actuator.gear_ratio
        self.ff_acc = c.acceleration_feedforward
        self.ndob_velocity = c.ndob_velocity
        self.f_resid = LowPass(c.ndob_residual_cutoff_hz, rate, c.filter_order)
        self._from_model = False  # the NDOB's velocity came from the stride model at the last step
        self._qd_prev: float | None = None
        self._e_prev = 0.0
        self._q_term_prev = 0.0
        self.u = 0.0  # Nm, last command (after the limiter)
        self.tau_hat = 0.0  # Nm
        self.qdd = 0.0

    def hold_zero(self) -> None:
        """Zero torque was sent outside :meth:`step` (a stall): the limiter starts from it."""
        self.u = 0.0
        self.limiter.state.last = 0.0

    @property
    def tau_hat_learning(self) -> float:
        """The estimate (Nm) the learning's error ``tau_d - tau_hat`` is taken against: its own
        observer's, or the control's without one."""
        return self.tau_hat if self.learning_ndob is None else self.learning_ndob.tau_hat

    @property
    def current(self) -> float:
        """Motor current (A) of the last command, ``i = u / (Kt N)``."""
        return self.u / self.kt_n

    def step(
        self,
        q_raw: float,
        qd_raw: float,
        tau_d: float,
        enabled: bool,
        scale: float = 1.0,
        qdd_pred: float = 0.0,
        qd_model: float | None = None,
        qd_model_jump: float = 0.0,
        learned_nm: float = 0.0,
    ) -> float:
        """One control step; returns the limited torque command (Nm).

        ``enabled=False`` commands zero (through the limiter's fast release). ``scale`` in
        [0, 1] multiplies the whole command (the shutdown ramp). ``qdd_pred``: the hip
        acceleration (rad/s^2) predicted by the stride model, used when
        ``acceleration_feedforward: stride``. ``qd_model``: the stride model's velocity
        (rad/s) at this sample, or None; with ``ndob_velocity: stride`` the NDOB then sees
        ``qd_model + lowpass(qd - qd_model)`` instead of the noisy motor velocity (a
        complementary filter: the repeating part from the precise encoder angle, the
        remainder from the motor's velocity, slowly). ``qd_model_jump``: how much the
        model's velocity jumped at this sample (a new stride's series). ``learned_nm``: the
        stride-to-stride learned correction (:mod:`exo_daemon.gait.stride_learning`), Nm.
        """
        q = self.f_q(q_raw)
        qd = self.f_qd(qd_raw)
        from_model = self.ndob_velocity == "stride" and qd_model is not None
        if from_model:
            assert qd_model is not None
            if qd_model_jump:  # the model changed at a stride event: keep qd_obs continuous
                self.f_resid.shift(-qd_model_jump)
            qd_obs = qd_model + self.f_resid(qd_raw - qd_model)
        else:
            qd_obs = qd
        if from_model != self._from_model:  # the model came or went (a start, an implausible cycle)
            self._from_model = from_model
            self.ndob.rebase(qd_obs)
        qdd = 0.0 if self._qd_prev is None else (qd - self._qd_prev) / self.dt
        self._qd_prev = qd
        self.qdd = self.f_qdd(qdd)
        # The NDOB sees the torque applied over the step that just ended.
        self.tau_hat = self.ndob.update(self.u, self._q_term_prev, qd_obs)
        if self.learning_ndob is not None:
            self.learning_ndob.update(self.u, self._q_term_prev, qd)
        q_term = self.c_visc * qd + self.g * math.sin(q)
        self._q_term_prev = q_term
        e = tau_d - self.tau_hat
        edot = self.f_edot((e - self._e_prev) / self.dt)
        self._e_prev = e
        if enabled:
            u = tau_d + self.kp * e + self.kd * edot + q_term + learned_nm
            if self.ff_acc == "encoder":
                u += self.m * self.qdd
            elif self.ff_acc == "stride":
                u += self.m * qdd_pred
            u *= scale
        else:
            u = 0.0
        self.u = self.limiter(u)
        return self.u

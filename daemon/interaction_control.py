"""Low-level interaction-torque control of one hip joint: filters -> NDOB -> PD -> limiter.

The law (paper eq. 29) is ``u = Kp e + Kd edot + M qddot + C qdot + G(q) + tau_d`` with
``e = tau_d - tau_hat`` from the NDOB. Our default, measured on the simulated exo (see
README and ``exo bench control``): no derivative term (``kd: 0``) and no acceleration
feed-forward, since both differentiate a quantized signal and the filtered acceleration
arrives ~15 ms late (fed forward, it adds nothing at Kp 0.5 and oscillates at Kp 1);
``kp: 1`` instead of 0.5 (2 already oscillates with the strap's resonance; the paper's
stability argument allows any positive gain); and a faster observer, ``ndob_x: 0.1``
instead of 0.3 (its 4.7 ms lag alone is 0.1-0.2 Nm RMS at 1.0-1.4 m/s). The paper's
literal form is ``kp: 0.5, kd: 0.005, ndob_x: 0.3, acceleration_feedforward: true``.

Sign convention: positive torque and angle are hip flexion; ``tau_int`` is the torque the
exo applies to the thigh.
"""

from __future__ import annotations

import math

from daemon.filters import LowPass
from daemon.ndob import NDOB
from daemon.torque_limiter import TorqueLimiter


class LegController:
    def __init__(self, cfg, dt: float) -> None:
        c, d = cfg.control, cfg.dynamics
        rate = 1.0 / dt
        self.dt = dt
        self.kp, self.kd = c.kp, c.kd
        self.m, self.c_visc, self.g = d.inertia, d.damping, d.gravity
        self.f_q = LowPass(c.angle_cutoff_hz, rate, c.filter_order)
        self.f_qd = LowPass(c.velocity_cutoff_hz, rate, c.filter_order)
        self.f_qdd = LowPass(c.acceleration_cutoff_hz, rate, c.filter_order)
        self.f_edot = LowPass(c.error_rate_cutoff_hz, rate, c.filter_order)
        self.ndob = NDOB(d.inertia, c.ndob_x, dt)
        self.limiter = TorqueLimiter.from_settings(cfg.actuator, dt)
        self.kt_n = cfg.actuator.torque_constant * cfg.actuator.gear_ratio
        self.ff_acc = c.acceleration_feedforward
        self._qd_prev: float | None = None
        self._e_prev = 0.0
        self._q_term_prev = 0.0
        self.u = 0.0  # Nm, last command (after the limiter)
        self.tau_hat = 0.0  # Nm
        self.qdd = 0.0

    @property
    def current(self) -> float:
        """Motor current (A) of the last command, ``i = u / (Kt N)``."""
        return self.u / self.kt_n

    def step(self, q_raw: float, qd_raw: float, tau_d: float, enabled: bool, scale: float = 1.0) -> float:
        """One control step; returns the limited torque command (Nm).

        ``enabled=False`` commands zero (through the limiter's fast release). ``scale`` in
        [0, 1] multiplies the whole command (the shutdown ramp).
        """
        q = self.f_q(q_raw)
        qd = self.f_qd(qd_raw)
        qdd = 0.0 if self._qd_prev is None else (qd - self._qd_prev) / self.dt
        self._qd_prev = qd
        self.qdd = self.f_qdd(qdd)
        # The NDOB sees the torque applied over the step that just ended.
        self.tau_hat = self.ndob.update(self.u, self._q_term_prev, qd)
        q_term = self.c_visc * qd + self.g * math.sin(q)
        self._q_term_prev = q_term
        e = tau_d - self.tau_hat
        edot = self.f_edot((e - self._e_prev) / self.dt)
        self._e_prev = e
        if enabled:
            u = tau_d + self.kp * e + self.kd * edot + q_term
            if self.ff_acc:
                u += self.m * self.qdd
            u *= scale
        else:
            u = 0.0
        self.u = self.limiter(u)
        return self.u

"""Nonlinear disturbance observer of the interaction torque (paper eq. 27-28), pure maths.

Continuous form: ``Zdot = L(-Z - u + Q - P)``, ``tau_hat = -Z - P``, ``L = 1/(X M)``,
``P = qdot / X``, ``Q = C qdot + G(q)``. Substituting gives
``d tau_hat / dt = L (tau_int - tau_hat)`` with ``tau_int = u - M qddot - Q``: the estimate
is a first-order low-pass (rate ``L`` ~ 214 1/s for X = 0.3, M = 0.0156) of the
interaction torque, computed without differentiating twice.

Discretization: exact for a zero-order hold on ``u - Q`` and a piecewise-constant
acceleration over the step: with ``a = exp(-L dt)``,
``tau_hat+ = a tau_hat + (1 - a) (u - Q - M (qdot+ - qdot) / dt)``, i.e. ``Z+ = -tau_hat+ - P+``.
It is stable for every ``dt`` (0 < a < 1), unlike forward Euler, which diverges once
``L dt > 2`` (below ~107 Hz), and it reduces to the continuous law as ``dt -> 0``.
"""

from __future__ import annotations

import math


class NDOB:
    def __init__(self, inertia: float, x_gain: float, dt: float) -> None:
        if not (inertia > 0 and x_gain > 0 and dt > 0):
            raise ValueError(f"inertia, X and dt must be > 0, got {inertia}, {x_gain}, {dt}")
        self.m = inertia
        self.x = x_gain
        self.dt = dt
        self.rate = 1.0 / (x_gain * inertia)
        self.a = math.exp(-self.rate * dt)
        self.tau_hat = 0.0
        self._qdot_prev: float | None = None

    @property
    def z(self) -> float:
        """The observer state ``Z = -tau_hat - P`` of the paper's form."""
        return -self.tau_hat - (self._qdot_prev or 0.0) / self.x

    def reset(self, tau_hat: float = 0.0) -> None:
        self.tau_hat = tau_hat
        self._qdot_prev = None

    def rebase(self, qdot: float) -> None:
        """The velocity this observer is fed switches source (rad/s, its value now): taken as
        the previous one too, so the switch is not read as an acceleration (a jump of 1.5 rad/s
        in one 1 ms step would read as ``M * 1500`` = 23 Nm of interaction torque). Nothing
        to do before the first update."""
        if self._qdot_prev is not None:
            self._qdot_prev = qdot

    def update(self, u_prev: float, q_term: float, qdot: float) -> float:
        """Advance one step and return the estimate (Nm).

        ``u_prev``: the motor torque applied over the step just ended (Nm); ``q_term``:
        ``C qdot + G(q)`` over that step (Nm); ``qdot``: the velocity now (rad/s).
        """
        if self._qdot_prev is None:
            self._qdot_prev = qdot
        inertial = self.m * (qdot - self._qdot_prev) / self.dt
        self.tau_hat = self.a * self.tau_hat + (1.0 - self.a) * (u_prev - q_term - inertial)
        self._qdot_prev = qdot
        return self.tau_hat

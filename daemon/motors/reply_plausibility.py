"""Replies that do not follow from the commands: what can be told of a forged or broken motor.

CAN has no authentication: any node on the bus can send a frame with a motor's reply id.
What the driver can still check, per motor, from the replies alone:

* **one reply per command**: the AK80-9 answers each command once; more replies than
  commands since the last command means someone else is talking as that motor;
* **no jump**: between two replies the angle cannot move further than the joint's top
  speed allows in the time between them (plus a few encoder steps);
* **velocity consistent with angle**: over a short window the reported velocity must
  agree with the change of the reported angle.

Each failure is a reason the safety supervisor faults on (``reply_plausibility``). What
it cannot see: a forger that replays plausible angles in step with the commands while the
real motor is silent (:func:`daemon.control.safety.frozen_joint` catches a leg whose angle
stops while the other walks, after ``safety.frozen_joint_s``). The written limits are in
the README's security section.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

ENCODER_STEP_MARGIN_RAD = 0.02  # rad: quantization and noise allowed beyond the speed bound
VELOCITY_WINDOW_S = 0.02  # s of replies the velocity is compared over
VELOCITY_TOLERANCE_RAD_S = 1.5  # rad/s, plus VELOCITY_TOLERANCE_SHARE of the velocity
VELOCITY_TOLERANCE_SHARE = 0.3
MAX_REPLIES_PER_COMMAND = 2


@dataclass
class ReplyCheck:
    """The plausibility of one motor's replies; ``anomaly`` is the first reason found ("" if none)."""

    max_speed_rad_s: float
    anomaly: str = ""
    _since_command: int = 0
    _last: tuple[float, float] | None = None  # (t s, angle rad)
    _window: deque[tuple[float, float, float]] = field(default_factory=lambda: deque(maxlen=64))  # (t, angle, velocity)

    def command_sent(self) -> None:
        self._since_command = 0

    def reply(self, t: float, angle: float, velocity: float) -> None:
        """One reply at time ``t`` (s) with the reported angle (rad) and velocity (rad/s)."""
        self._since_command += 1
        if self._since_command > MAX_REPLIES_PER_COMMAND and not self.anomaly:
            self.anomaly = f"{self._since_command} replies to one command: another node is sending as this motor"
        if self._last is not None and not self.anomaly:
            t0, a0 = self._last
            allowed = self.max_speed_rad_s * max(t - t0, 0.0) + ENCODER_STEP_MARGIN_RAD
            if abs(angle - a0) > allowed:
                self.anomaly = f"angle jumped {angle - a0:+.3f} rad in {1e3 * max(t - t0, 0.0):.1f} ms (at most {allowed:.3f} possible)"
        self._last = (t, angle)
        w = self._window
        w.append((t, angle, velocity))
        while w and t - w[0][0] > VELOCITY_WINDOW_S:
            w.popleft()
        if len(w) >= 5 and not self.anomaly:
            span = w[-1][0] - w[0][0]
            if span >= 0.5 * VELOCITY_WINDOW_S:
                moved = (w[-1][1] - w[0][1]) / span
                reported = sum(v for _, _, v in w) / len(w)
                tol = VELOCITY_TOLERANCE_RAD_S + VELOCITY_TOLERANCE_SHARE * abs(reported)
                if abs(reported - moved) > tol:
                    self.anomaly = f"velocity {reported:+.2f} rad/s reported while the angle moves at {moved:+.2f} rad/s"

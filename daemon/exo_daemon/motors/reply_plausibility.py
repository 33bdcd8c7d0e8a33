"""Replies that do not follow from the commands: what can be told of a forged or broken motor.

CAN has no authentication: any node on the bus can send a frame with a motor's reply id.
What the driver can still check, per motor, from the replies alone:

* **one reply per command**: the AK80-9 answers each command once; more replies than
  commands sent (counted with a credit of up to ``MAX_REPLY_CREDIT`` frames, so replies
  that arrive late are fine) means someone else is talking as that motor;
* **no jump**: between two replies the angle cannot move further than the joint's top
  speed allows in the time between them (plus ``REPLY_JITTER_S`` of arrival jitter and a
  few encoder steps);
* **velocity consistent with angle**: over a short window the reported velocity must
  agree with the change of the reported angle, in ``VELOCITY_STRIKES`` windows in a row
  (one window can be skewed by replies that arrive late and together).

Times are the frames' own receive times on the wall clock where the bus gives them (real
time), so replies read together at one tick keep their spacing.

Each failure is a reason the safety supervisor faults on (``reply_plausibility``); the
checks go on after one, so that the driver knows how long the replies have been plausible
since (a reset needs ``safety.fault_reset_plausible_s`` of them). What
it cannot see: a forger that replays plausible angles in step with the commands while the
real motor is silent (:func:`exo_daemon.control.safety.frozen_joint` catches a leg whose angle
stops while the other walks, after ``safety.frozen_joint_s``). The written limits are in
the README's security section.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

ENCODER_STEP_MARGIN_RAD = 0.02  # rad: quantization and noise allowed beyond the speed bound
# s added to the time between two replies' arrivals: replies that queued behind a late frame
# (a busy bus process, a TCP socketcand link) arrive closer together than they were measured
REPLY_JITTER_S = 0.005
VELOCITY_WINDOW_S = 0.02  # s of replies the velocity is compared over
VELOCITY_TOLERANCE_RAD_S = 1.5  # rad/s, plus VELOCITY_TOLERANCE_SHARE of the velocity
VELOCITY_TOLERANCE_SHARE = 0.3
VELOCITY_STRIKES = 3  # consecutive windows that disagree before it is an anomaly
# Replies owed for frames sent, at most: a bus process starved for up to a second answers
# its backlog late and together, one reply per command still. A silent motor is a fault
# after ``safety.reply_timeout_s`` anyway, and while the real motor answers the credit stays
# near 0, so a forger's extra replies show within two frames whatever the cap.
MAX_REPLY_CREDIT = 1000


@dataclass
class ReplyCheck:
    """The plausibility of one motor's replies; ``anomaly`` is the latest reason found ("" if none)."""

    max_speed_rad_s: float
    anomaly: str = ""
    _credit: int = 0  # replies still owed for frames sent
    _strikes: int = 0
    _window_end: float = -float("inf")
    _last: tuple[float, float] | None = None  # (t s, angle rad)
    _window: deque[tuple[float, float, float]] = field(default_factory=lambda: deque(maxlen=64))  # (t, angle, velocity)

    def command_sent(self) -> None:
        self._credit = min(self._credit + 1, MAX_REPLY_CREDIT)

    def reply(self, t: float, angle: float, velocity: float) -> str | None:
        """One reply at time ``t`` (s) with the reported angle (rad) and velocity (rad/s);
        why it is implausible, or None."""
        why: str | None = None
        self._credit -= 1
        if self._credit < -1:
            why = "more replies than commands sent: another node is sending as this motor"
            self._credit = 0  # each further extra reply shows again, and none stays owed
        if self._last is not None and why is None:
            t0, a0 = self._last
            allowed = self.max_speed_rad_s * (max(t - t0, 0.0) + REPLY_JITTER_S) + ENCODER_STEP_MARGIN_RAD
            if abs(angle - a0) > allowed:
                why = f"angle jumped {angle - a0:+.3f} rad in {1e3 * max(t - t0, 0.0):.1f} ms (at most {allowed:.3f} possible)"
        self._last = (t, angle)
        w = self._window
        w.append((t, angle, velocity))
        while w and t - w[0][0] > VELOCITY_WINDOW_S:
            w.popleft()
        if len(w) >= 5 and why is None and t - self._window_end >= VELOCITY_WINDOW_S:
            span = w[-1][0] - w[0][0]
            if span >= 0.5 * VELOCITY_WINDOW_S:
                self._window_end = t  # windows do not overlap: each strike is new evidence
                moved = (w[-1][1] - w[0][1]) / span
                reported = sum(v for _, _, v in w) / len(w)
                tol = VELOCITY_TOLERANCE_RAD_S + VELOCITY_TOLERANCE_SHARE * abs(reported)
                self._strikes = self._strikes + 1 if abs(reported - moved) > tol else 0
                if self._strikes >= VELOCITY_STRIKES:
                    why = f"velocity {reported:+.2f} rad/s reported while the angle moves at {moved:+.2f} rad/s"
                    self._strikes = 0
        if why is not None:
            self.anomaly = why
        return why

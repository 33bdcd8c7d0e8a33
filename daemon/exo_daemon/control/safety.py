"""Safety supervisor: small composable checks and the off / assist / fault state machine.

Every tick the supervisor runs each check on a :class:`SafetyContext`; a check returns
``None`` when all is well or a reason. Any reason moves the daemon to ``fault`` with
every reason recorded; in ``fault`` and ``off`` the controller commands zero torque,
which the limiter's release rate brings from peak to zero within
``peak / release_rate`` (7.5 ms at 15 Nm, 2000 Nm/s). A motor reply missing for
``reply_timeout_s`` (10 ms) is detected on the first tick after it, so torque is zero
within ``reply_timeout_s + 1 tick + 7.5 ms`` = 18.5 ms at 1 kHz: the bound we state is 20 ms.
The first ``grace_s`` (0.5 s) after start are exempt, while the motors answer their first frames.
A fault is left only by an explicit :meth:`Supervisor.reset` once every check passes.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum

from exo_daemon.motors.can_ak80 import ERROR_CODES
from exo_daemon.settings import ActuatorSettings, SafetySettings


class State(StrEnum):
    OFF = "off"
    ASSIST = "assist"
    FAULT = "fault"


@dataclass
class SafetyContext:
    now: float  # s
    started_at: float  # s
    reply_age: dict[str, float]  # s since each motor's last reply
    motor_error: dict[str, int]
    temperature: dict[str, float]  # degC
    angle: dict[str, float]  # rad
    consecutive_send_errors: int = 0
    tick_gap_s: float = 0.0  # s since the previous tick began (0 on the first)
    reply_anomaly: dict[str, str] = field(default_factory=dict)  # leg -> why its replies are implausible
    assisting: bool = False  # the previous tick commanded assistance


Check = Callable[[SafetyContext], "str | None"]


def _ms(age_s: float) -> str:
    return "never" if age_s == float("inf") else f"{age_s * 1e3:.0f} ms"


def reply_timeout(timeout_s: float, grace_s: float = 0.5) -> Check:
    def check(ctx: SafetyContext) -> str | None:
        if ctx.now - ctx.started_at < grace_s:
            return None
        stale = [f"{leg} ({_ms(age)})" for leg, age in ctx.reply_age.items() if age > timeout_s]
        return f"motor reply missing: {', '.join(stale)}" if stale else None

    return check


def motor_error() -> Check:
    def check(ctx: SafetyContext) -> str | None:
        bad = [f"{leg}: {ERROR_CODES.get(code, f'code {code}')}" for leg, code in ctx.motor_error.items() if code]
        return f"motor error: {', '.join(bad)}" if bad else None

    return check


def over_temperature(max_c: float) -> Check:
    def check(ctx: SafetyContext) -> str | None:
        hot = [f"{leg} {t:.0f} degC" for leg, t in ctx.temperature.items() if t == t and t > max_c]
        return f"over-temperature (> {max_c:g} degC): {', '.join(hot)}" if hot else None

    return check


def joint_range(max_rad: float) -> Check:
    def check(ctx: SafetyContext) -> str | None:
        out = [f"{leg} {q:.2f} rad" for leg, q in ctx.angle.items() if abs(q) > max_rad]
        return f"joint angle beyond +-{max_rad:g} rad: {', '.join(out)}" if out else None

    return check


def loop_stall(max_gap_s: float) -> Check:
    """A gap between two ticks longer than ``max_gap_s``: everything the loop knew is stale
    (replies, phase, the limiter's last command), so it must not carry on assisting."""

    def check(ctx: SafetyContext) -> str | None:
        return f"control loop stalled for {1e3 * ctx.tick_gap_s:.0f} ms" if ctx.tick_gap_s > max_gap_s else None

    return check


def reply_plausibility() -> Check:
    """Replies that do not follow from the commands (:mod:`exo_daemon.motors.reply_plausibility`)."""

    def check(ctx: SafetyContext) -> str | None:
        bad = [f"{leg}: {why}" for leg, why in ctx.reply_anomaly.items()]
        return f"implausible motor replies ({'; '.join(bad)})" if bad else None

    return check


def frozen_joint(hold_s: float, still_rad: float = 0.003, walking_rad: float = 0.15, every_s: float = 0.02) -> Check:
    """While assisting, one hip angle that stays within ``still_rad`` for ``hold_s`` while the
    other swings over ``walking_rad``: a motor whose replies are replayed or stuck."""
    samples: deque[tuple[float, float, float]] = deque()
    last = [-float("inf")]

    def check(ctx: SafetyContext) -> str | None:
        if not ctx.assisting:
            samples.clear()
            return None
        if ctx.now - last[0] < every_s:
            return None
        last[0] = ctx.now
        samples.append((ctx.now, ctx.angle.get("left", 0.0), ctx.angle.get("right", 0.0)))
        while samples and ctx.now - samples[0][0] > hold_s:
            samples.popleft()
        if len(samples) < 3 or samples[-1][0] - samples[0][0] < 0.95 * hold_s:
            return None
        span = {leg: max(s[i] for s in samples) - min(s[i] for s in samples) for i, leg in ((1, "left"), (2, "right"))}
        for leg, other in (("left", "right"), ("right", "left")):
            if span[leg] < still_rad and span[other] > walking_rad:
                return f"{leg} hip angle frozen for {hold_s:g} s while the {other} walks (a silent motor, or its replies replayed)"
        return None

    return check


def bus_errors(max_consecutive: int = 3) -> Check:
    def check(ctx: SafetyContext) -> str | None:
        n = ctx.consecutive_send_errors
        return f"CAN send failing ({n} in a row): bus-off or interface down" if n >= max_consecutive else None

    return check


MAX_FAULTS = 20  # reasons kept per fault (one per kind)


def _kind(reason: str) -> str:
    """What a reason is about, without its numbers: the text before its first ':'."""
    return reason.split(":", 1)[0]


@dataclass
class Supervisor:
    checks: list[Check]
    state: State = State.OFF
    faults: list[str] = field(default_factory=list)
    fault_time: float | None = None
    _estop: str | None = None
    _want_assist: bool = False
    _reset_requested: bool = False
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    @classmethod
    def from_settings(cls, safety: SafetySettings, actuator: ActuatorSettings) -> Supervisor:
        """The daemon's checks: reply timeout, motor error, temperature, joint range, bus errors."""
        return cls(
            [
                reply_timeout(safety.reply_timeout_s),
                motor_error(),
                over_temperature(actuator.max_temperature_c),
                joint_range(safety.max_joint_angle_rad),
                loop_stall(safety.max_tick_gap_s),
                reply_plausibility(),
                frozen_joint(safety.frozen_joint_s),
                bus_errors(),
            ]
        )

    # Requests may come from other threads (network, signal handlers).
    def request_assist(self) -> bool:
        """Ask for assistance; refused (False) while in fault: a fault needs :meth:`reset` first."""
        with self._lock:
            if self.state == State.FAULT:
                return False
            self._want_assist = True
            return True

    def request_off(self) -> None:
        with self._lock:
            self._want_assist = False

    def estop(self, reason: str = "e-stop") -> None:
        with self._lock:
            self._estop = reason
            self._want_assist = False

    def reset(self) -> None:
        """Ask to leave ``fault`` for ``off``; honoured at the next tick only if every check passes."""
        with self._lock:
            self._estop = None
            self._reset_requested = True

    def evaluate(self, ctx: SafetyContext) -> State:
        reasons = [r for r in (c(ctx) for c in self.checks) if r]
        with self._lock:
            if self._estop:
                reasons.append(self._estop)
            reset = self._reset_requested
            self._reset_requested = False
            want = self._want_assist
        if reasons:
            with self._lock:
                self._want_assist = False
            if self.state != State.FAULT:
                self.fault_time = ctx.now
            self.state = State.FAULT
            kinds = {_kind(f) for f in self.faults}
            for r in reasons:  # the first reason of each kind: the list stays short however long the fault lasts
                if _kind(r) not in kinds and len(self.faults) < MAX_FAULTS:
                    self.faults.append(r)
                    kinds.add(_kind(r))
        elif self.state == State.FAULT:
            if reset:
                self.state, self.faults, self.fault_time = State.OFF, [], None
        else:
            self.state = State.ASSIST if want else State.OFF
        return self.state

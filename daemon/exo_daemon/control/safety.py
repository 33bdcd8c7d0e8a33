"""Safety supervisor: small composable checks and the off / assist / fault state machine.

Every tick the supervisor runs each check on a :class:`SafetyContext`; a check returns
``None`` when all is well or a reason. Any reason moves the daemon to ``fault`` with
every reason recorded; in ``fault`` and ``off`` the controller commands zero torque,
which the limiter's release rate brings from peak to zero within
``peak / release_rate`` (7.5 ms at 15 Nm, 2000 Nm/s). A motor reply missing for
``reply_timeout_s`` (10 ms) is detected on the first tick after it, so torque is zero
within ``reply_timeout_s + 1 tick + 7.5 ms`` = 18.5 ms at 1 kHz: the bound we state is 20 ms.
The first ``grace_s`` (0.5 s) after start are exempt, while the motors answer their first frames.
A fault is left only by an explicit :meth:`Supervisor.reset`, which clears each fault whose
condition no longer holds and says which stay and why (:class:`ResetOutcome`): a fault
whose condition still holds is never cleared, and implausible motor replies hold for
``safety.fault_reset_plausible_s`` of plausible replies after the last implausible one.

The fault list has one :class:`Fault` per kind (the check that found it): its latest text,
how many times it began, when. Every fault, reset and state change is also put on
:attr:`Supervisor.notes` for the daemon's log (:mod:`exo_daemon.fault_log`), never logged
from the control thread itself.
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
    reply_anomaly_age: dict[str, float] = field(default_factory=dict)  # leg -> s since its last implausible reply
    malformed_frames: int = 0  # frames the CAN interface could not decode, new since the previous tick
    malformed_total: int = 0  # ... since the start
    last_malformed: str = ""  # the latest of them, as received (cut short)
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


def malformed_frames() -> Check:
    """Frames the CAN interface delivered that are no CAN frame (a socketcand server sending
    garbage): the link cannot be trusted while they come."""

    def check(ctx: SafetyContext) -> str | None:
        if not ctx.malformed_frames:
            return None
        return f"CAN interface sent malformed frames ({ctx.malformed_total} so far, latest {ctx.last_malformed!r})"

    return check


MAX_FAULTS = 20  # kinds of fault kept (one entry each)
MAX_NOTES = 256  # notes for the log waiting to be written, at most (the oldest go first)
ESTOP = "estop"  # the kind of an e-stop fault


@dataclass
class Fault:
    """One kind of fault: its latest text, how many times it began, when (s, loop clock)."""

    kind: str  # the check that found it (``reply_timeout``, ``bus_errors``, ... or ``estop``)
    text: str  # the latest reason
    first_t: float
    last_t: float  # the last tick its condition held
    count: int = 1  # times the condition began (held on a tick after one where it did not)
    active: bool = True  # its condition held at the last tick

    def describe(self) -> str:
        """The text a person reads: the latest reason, and the count if it began more than once."""
        return self.text if self.count == 1 else f"{self.text} ({self.count} times)"


@dataclass(frozen=True)
class ResetOutcome:
    """What a reset did: the state after it, the faults it cleared, those that stay and why."""

    state: State
    cleared: tuple[Fault, ...]
    stays: tuple[tuple[Fault, str], ...]  # (fault, why it stays)

    def detail(self) -> dict[str, object]:
        """The reply's fields (plain JSON): ``state``, ``cleared`` (texts), ``stays`` (kind, text, why)."""
        return {
            "state": self.state.value,
            "cleared": [f.describe() for f in self.cleared],
            "stays": [{"kind": f.kind, "fault": f.describe(), "why": why} for f, why in self.stays],
        }


@dataclass
class Supervisor:
    """The checks (each with the kind of fault it finds) and the off / assist / fault state.

    ``plausible_s``: implausible motor replies stay a fault that a reset cannot clear until
    the replies have been plausible this long (``safety.fault_reset_plausible_s``)."""

    checks: list[tuple[str, Check]]
    plausible_s: float = 5.0
    state: State = State.OFF
    fault_time: float | None = None
    notes: deque[tuple[str, str]] = field(default_factory=lambda: deque(maxlen=MAX_NOTES))  # (key, line) for the log
    _faults: dict[str, Fault] = field(default_factory=dict)
    _texts: tuple[str, ...] = ()
    _kinds: tuple[str, ...] = ()
    _anomaly_age: dict[str, float] = field(default_factory=dict)
    _estop: str | None = None
    _want_assist: bool = False
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    @classmethod
    def from_settings(cls, safety: SafetySettings, actuator: ActuatorSettings) -> Supervisor:
        """The daemon's checks: reply timeout, motor error, temperature, joint range, stall,
        reply plausibility, frozen joint, bus errors, malformed frames."""
        return cls(
            [
                ("reply_timeout", reply_timeout(safety.reply_timeout_s)),
                ("motor_error", motor_error()),
                ("over_temperature", over_temperature(actuator.max_temperature_c)),
                ("joint_range", joint_range(safety.max_joint_angle_rad)),
                ("loop_stall", loop_stall(safety.max_tick_gap_s)),
                ("reply_plausibility", reply_plausibility()),
                ("frozen_joint", frozen_joint(safety.frozen_joint_s)),
                ("bus_errors", bus_errors()),
                ("malformed_frames", malformed_frames()),
            ],
            plausible_s=safety.fault_reset_plausible_s,
        )

    @property
    def faults(self) -> tuple[str, ...]:
        """One text per kind of fault, oldest first (see :meth:`Fault.describe`)."""
        return self._texts

    @property
    def fault_kinds(self) -> tuple[str, ...]:
        """The kinds of :attr:`faults`, in the same order."""
        return self._kinds

    def fault_list(self) -> list[Fault]:
        """A copy of each fault."""
        with self._lock:
            return [Fault(**vars(f)) for f in self._faults.values()]

    def _note(self, key: str, line: str) -> None:
        self.notes.append((key, line))

    def _refresh(self) -> None:
        self._texts = tuple(f.describe() for f in self._faults.values())
        self._kinds = tuple(self._faults)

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

    def _why_stays(self, f: Fault) -> str:
        if f.kind == "reply_plausibility":
            legs = {leg: age for leg, age in self._anomaly_age.items() if age <= self.plausible_s}
            ago = ", ".join(f"{leg} {age:.1f} s ago" for leg, age in sorted(legs.items())) or "just now"
            return (
                f"the last implausible reply came {ago}: a reset needs {self.plausible_s:g} s of plausible replies "
                "(safety.fault_reset_plausible_s)"
            )
        return "its condition still holds at the last check"

    def reset(self) -> ResetOutcome:
        """Leave ``fault`` for ``off`` if no fault's condition holds any more: clear every
        fault whose condition no longer holds (an e-stop is cleared by the reset itself) and
        say which stay and why. The state stays ``fault`` while any stays."""
        with self._lock:
            self._estop = None
            if ESTOP in self._faults:
                self._faults[ESTOP].active = False
            if self.state != State.FAULT:
                return ResetOutcome(self.state, (), ())
            cleared = tuple(f for f in self._faults.values() if not f.active)
            stays = tuple((f, self._why_stays(f)) for f in self._faults.values() if f.active)
            for f in cleared:
                del self._faults[f.kind]
            if not stays:
                self.state, self.fault_time, self._want_assist = State.OFF, None, False
            self._refresh()
            gone = "; ".join(f.describe() for f in cleared) or "nothing"
            if stays:
                kept = "; ".join(f"{f.describe()} ({why})" for f, why in stays)
                self._note("reset", f"fault reset: cleared {gone}; stays in fault: {kept}")
            else:
                self._note("reset", f"fault reset: cleared {gone}; state off")
            return ResetOutcome(self.state, cleared, stays)

    def evaluate(self, ctx: SafetyContext) -> State:
        found = [(kind, r) for kind, c in self.checks if (r := c(ctx))]
        with self._lock:
            if self._estop:
                found.append((ESTOP, self._estop))
            self._anomaly_age = ctx.reply_anomaly_age
            changed = False
            now_active = {kind for kind, _ in found}
            for old in self._faults.values():
                if old.active and old.kind not in now_active:
                    old.active = False
            for kind, r in found:
                f = self._faults.get(kind)
                if f is None:
                    if len(self._faults) < MAX_FAULTS:
                        self._faults[kind] = Fault(kind, r, ctx.now, ctx.now)
                        self._note(kind, f"fault: {r}")
                        changed = True
                    continue
                if not f.active:  # it began again
                    f.count += 1
                    self._note(kind, f"fault again ({f.count} times): {r}")
                    changed = True
                f.active, f.last_t = True, ctx.now
                if f.text != r:
                    f.text, changed = r, True
            if changed:
                self._refresh()
            before = self.state
            if found:
                self._want_assist = False
                if self.state != State.FAULT:
                    self.fault_time = ctx.now
                self.state = State.FAULT
            elif self.state != State.FAULT:
                self.state = State.ASSIST if self._want_assist else State.OFF
            if self.state != before:
                self._note("state", f"state {before.value} -> {self.state.value}" + (f": {found[0][1]}" if found else ""))
        return self.state

"""The wire protocol between the exo daemon, the PbBO service and the panel: the one module.

Every key lives under ``exo/<device_id>/``; every message is a JSON object
``{"v": PROTOCOL_VERSION, "type": <type>, ...fields}``, at most ``MAX_MESSAGE_BYTES``.
:func:`decode` is strict: wrong version, unknown type, unknown or missing field, wrong
field type, non-finite number or an oversized payload raise :class:`ProtocolError`
with a message that says why; a queryable answers that message in an ``error`` reply
and changes nothing.

Keys (``<id>`` = device id; D = daemon, S = PbBO service, P = panel):

=================================  ========  ==================  ================================
key                                who       kind                messages
=================================  ========  ==================  ================================
``exo/<id>/alive``                 D         liveliness token    (presence of the daemon)
``exo/<id>/telemetry``             D         publisher (drop)    ``telemetry``: batches of samples
``exo/<id>/status``                D         publisher           ``status``: state, faults, profile
``exo/<id>/cmd/apply``             D         queryable           ``apply`` -> ``reply``
``exo/<id>/cmd/table``             D         queryable           ``table_get`` / ``table_set`` -> ``table``
``exo/<id>/cmd/state``             D         queryable           ``state_request`` -> ``reply``
``exo/<id>/cmd/estop``             D         queryable           ``estop`` -> ``reply``
``exo/<id>/laptop/alive``          S         liveliness token    (presence of the laptop)
``exo/<id>/session/state``         S         publisher           ``session_state``
``exo/<id>/session/vote``          S         queryable           ``vote`` -> ``vote_ack``
``exo/<id>/session/control``       S         queryable           ``session_control`` -> ``reply``
=================================  ========  ==================  ================================
"""

from __future__ import annotations

import json
import math
from dataclasses import MISSING, asdict, dataclass, field, fields
from typing import Any, ClassVar, get_type_hints

PROTOCOL_VERSION = 1
MAX_MESSAGE_BYTES = 256 * 1024


class ProtocolError(ValueError):
    """A message that cannot be accepted; ``str()`` says why."""


def keys(device_id: str) -> dict[str, str]:
    """All key expressions of one device."""
    base = f"exo/{device_id}"
    return {
        "alive": f"{base}/alive",
        "telemetry": f"{base}/telemetry",
        "status": f"{base}/status",
        "apply": f"{base}/cmd/apply",
        "table": f"{base}/cmd/table",
        "state": f"{base}/cmd/state",
        "estop": f"{base}/cmd/estop",
        "laptop_alive": f"{base}/laptop/alive",
        "session_state": f"{base}/session/state",
        "vote": f"{base}/session/vote",
        "session_control": f"{base}/session/control",
    }


# --- messages ------------------------------------------------------------------------------
_REGISTRY: dict[str, type[Message]] = {}


@dataclass(frozen=True)
class Message:
    TYPE: ClassVar[str] = ""

    def __init_subclass__(cls, **kw: Any) -> None:
        super().__init_subclass__(**kw)
        if cls.TYPE:
            _REGISTRY[cls.TYPE] = cls

    def check(self) -> None:
        """Cross-field validation (raise :class:`ProtocolError`)."""


@dataclass(frozen=True)
class Apply(Message):
    """Which profile the daemon assists with: ``trial`` (fixed params), ``table`` or ``off``."""

    TYPE: ClassVar[str] = "apply"
    mode: str
    params: list[float] | None = None  # [a1 %, b1 Nm, a2 %, b2 Nm, a3 %, b3 Nm], mode trial only
    label: str = ""  # e.g. "session 3 iteration 4 option A" (shown in telemetry)

    def check(self) -> None:
        if self.mode not in ("trial", "table", "off"):
            raise ProtocolError(f"apply.mode must be 'trial', 'table' or 'off', got {self.mode!r}")
        if self.mode == "trial" and (self.params is None or len(self.params) != 6):
            raise ProtocolError("apply.params must be 6 numbers [a1, b1, a2, b2, a3, b3] for a trial")
        if self.mode != "trial" and self.params is not None:
            raise ProtocolError("apply.params is only for mode 'trial'")


@dataclass(frozen=True)
class TableGet(Message):
    TYPE: ClassVar[str] = "table_get"


@dataclass(frozen=True)
class TableSet(Message):
    """Set one speed's row (``speed_mps`` + ``params``) or replace every row (``rows``)."""

    TYPE: ClassVar[str] = "table_set"
    speed_mps: float | None = None
    params: list[float] | None = None
    rows: list[dict] | None = None

    def check(self) -> None:
        one = self.speed_mps is not None or self.params is not None
        if one == (self.rows is not None):
            raise ProtocolError("table_set needs either speed_mps and params, or rows")
        if one and (self.speed_mps is None or self.params is None or len(self.params) != 6):
            raise ProtocolError("table_set needs speed_mps and 6 params")
        for r in self.rows or []:
            if set(r) != {"speed_mps", "params"}:
                raise ProtocolError("each row needs exactly speed_mps and params")


@dataclass(frozen=True)
class Table(Message):
    TYPE: ClassVar[str] = "table"
    rows: list[dict]
    ok: bool = True
    error: str = ""


@dataclass(frozen=True)
class StateRequest(Message):
    TYPE: ClassVar[str] = "state_request"
    op: str  # assist | off | reset

    def check(self) -> None:
        if self.op not in ("assist", "off", "reset"):
            raise ProtocolError(f"state_request.op must be 'assist', 'off' or 'reset', got {self.op!r}")


@dataclass(frozen=True)
class EStop(Message):
    TYPE: ClassVar[str] = "estop"
    reason: str = "e-stop"
    source: str = ""


@dataclass(frozen=True)
class Reply(Message):
    """Answer of every command queryable."""

    TYPE: ClassVar[str] = "reply"
    ok: bool
    error: str = ""
    detail: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Telemetry(Message):
    """A batch of samples; ``columns`` names the entries of each row (see ``TELEMETRY_COLUMNS``)."""

    TYPE: ClassVar[str] = "telemetry"
    columns: list[str]
    rows: list[list[float | None]]
    dropped: int = 0  # samples the daemon dropped since the previous batch (slow network)

    def check(self) -> None:
        if len(set(self.columns)) != len(self.columns):
            raise ProtocolError("telemetry.columns names a column twice")
        n = len(self.columns)
        for i, r in enumerate(self.rows):
            if len(r) != n:
                raise ProtocolError(f"telemetry.rows[{i}] has {len(r)} entries, but columns name {n}")


TELEMETRY_COLUMNS = [
    "t",  # s, daemon clock
    "phase",  # %, left leg
    "cycle_time",  # s
    "speed",  # m/s, estimate
    "q_l", "q_r",  # rad
    "tau_d_l", "tau_d_r",  # Nm, desired interaction torque
    "tau_hat_l", "tau_hat_r",  # Nm, NDOB estimate
    "u_l", "u_r",  # Nm, motor torque command
    "i_l", "i_r",  # A, motor current
    "temp_l", "temp_r",  # degC
    "tau_true_l", "tau_true_r",  # Nm, simulation truth (None on hardware)
    "speed_true",  # m/s, simulation truth (None on hardware)
]  # fmt: skip


@dataclass(frozen=True)
class Status(Message):
    TYPE: ClassVar[str] = "status"
    device_id: str
    state: str  # off / assist / fault
    faults: list[str]
    mode: str  # off / table / trial
    params: list[float] | None  # active profile (trial params or the table at the present speed)
    label: str
    strides: int  # gait cycles completed (left leg), for trials measured in strides
    speed: float | None
    t: float
    laptop_present: bool
    events: list[str] = field(default_factory=list)  # the last few notable events, newest last
    table: list[dict] = field(default_factory=list)


@dataclass(frozen=True)
class Vote(Message):
    """A wearer's vote on the current pair. ``vote_id`` makes a repeated vote harmless."""

    TYPE: ClassVar[str] = "vote"
    vote_id: str
    session_id: int
    iteration: int  # 0-based index of the comparison voted on
    choice: str  # A | B | none

    def check(self) -> None:
        if self.choice not in ("A", "B", "none"):
            raise ProtocolError(f"vote.choice must be 'A', 'B' or 'none', got {self.choice!r}")
        if not 1 <= len(self.vote_id) <= 64:
            raise ProtocolError("vote.vote_id must be 1 to 64 characters")


@dataclass(frozen=True)
class VoteAck(Message):
    TYPE: ClassVar[str] = "vote_ack"
    ok: bool
    stored: bool = False
    duplicate: bool = False
    error: str = ""


@dataclass(frozen=True)
class SessionControl(Message):
    """``try`` A or B again (option ``A``/``B``), or ``next`` (skip the rest of a trial)."""

    TYPE: ClassVar[str] = "session_control"
    op: str
    option: str = ""

    def check(self) -> None:
        if self.op not in ("try", "next"):
            raise ProtocolError(f"session_control.op must be 'try' or 'next', got {self.op!r}")
        if self.op == "try" and self.option not in ("A", "B"):
            raise ProtocolError("session_control try needs option 'A' or 'B'")


@dataclass(frozen=True)
class SessionState(Message):
    TYPE: ClassVar[str] = "session_state"
    session_id: int
    wearer: str
    speed_mps: float
    phase: str  # starting / trial_A / trial_B / vote / validation / done
    iteration: int  # 0-based comparison index (optimization then validation)
    total: int  # optimization votes + validation pairs
    votes_stored: int
    option_a: list[float] | None
    option_b: list[float] | None
    past: list[list[float]] = field(default_factory=list)  # every proposal so far (Fig. 5a)
    validation: bool = False  # blind: nothing tells which option is the optimized one
    va: float | None = None
    best: list[float] | None = None
    message: str = ""


# --- encoding ------------------------------------------------------------------------------
def encode(msg: Message) -> bytes:
    data = {"v": PROTOCOL_VERSION, "type": msg.TYPE} | asdict(msg)
    return json.dumps(data, separators=(",", ":"), allow_nan=False).encode()


def _check_value(name: str, tp: Any, value: Any) -> Any:
    origin = getattr(tp, "__origin__", None)
    args = getattr(tp, "__args__", ())
    if type(None) in args:  # Optional
        if value is None:
            return None
        inner = [a for a in args if a is not type(None)]
        return _check_value(name, inner[0], value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ProtocolError(f"{name} must be a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ProtocolError(f"{name} must be an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ProtocolError(f"{name} must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ProtocolError(f"{name} must be a string, got {value!r}")
        return value
    if origin is list:
        if not isinstance(value, list):
            raise ProtocolError(f"{name} must be a list, got {type(value).__name__}")
        return [_check_value(f"{name}[{i}]", args[0], v) for i, v in enumerate(value)] if args else value
    if tp is dict or origin is dict:
        if not isinstance(value, dict):
            raise ProtocolError(f"{name} must be an object, got {type(value).__name__}")
        return value
    return value


def _refuse_constant(name: str) -> None:
    raise ValueError(f"{name} is not a number this protocol accepts")


def decode(payload: bytes | bytearray | memoryview | None, expect: type[Message] | tuple[type[Message], ...] | None = None) -> Message:
    """Parse and validate one message; raise :class:`ProtocolError` saying why not."""
    if payload is None:
        raise ProtocolError("empty payload: expected a JSON message")
    raw = bytes(payload)
    if len(raw) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"message too large: {len(raw)} bytes > {MAX_MESSAGE_BYTES}")
    try:
        data = json.loads(raw.decode("utf-8"), parse_constant=_refuse_constant)
    except (UnicodeDecodeError, ValueError) as err:
        raise ProtocolError(f"not a JSON message: {err}") from None
    if not isinstance(data, dict):
        raise ProtocolError("a message must be a JSON object")
    version = data.pop("v", None)
    if version != PROTOCOL_VERSION:
        raise ProtocolError(f"protocol version {version!r} not supported (this side speaks {PROTOCOL_VERSION})")
    mtype = data.pop("type", None)
    cls = _REGISTRY.get(mtype) if isinstance(mtype, str) else None
    if cls is None:
        raise ProtocolError(f"unknown message type {mtype!r}")
    if expect is not None and not issubclass(cls, expect):
        want = expect if isinstance(expect, tuple) else (expect,)
        raise ProtocolError(f"expected a {' or '.join(c.TYPE for c in want)} message here, got {mtype!r}")
    hints = get_type_hints(cls)
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ProtocolError(f"unknown field {unknown[0]!r} in {mtype} (known: {', '.join(sorted(known))})")
    kwargs = {}
    for name, f in known.items():
        if name in data:
            kwargs[name] = _check_value(f"{mtype}.{name}", hints[name], data[name])
        elif f.default is MISSING and f.default_factory is MISSING:
            raise ProtocolError(f"{mtype}.{name} is required")
    msg = cls(**kwargs)
    msg.check()
    return msg


def error_reply(err: Exception) -> bytes:
    return encode(Reply(ok=False, error=str(err)))


def ok_reply(**detail: Any) -> bytes:
    return encode(Reply(ok=True, detail=detail))

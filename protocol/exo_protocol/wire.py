"""The wire protocol between the exo daemon, the PbBO service and the panel: the one module.

Every key lives under ``exo/<device_id>/``; every message is a JSON object
``{"v": PROTOCOL_VERSION, "type": <type>, ...fields}``, at most ``MAX_MESSAGE_BYTES``.
:func:`decode` is strict: wrong version, unknown type, unknown or missing field, wrong
field type, non-finite number or an oversized payload raise :class:`ProtocolError`
with a message that says why; a queryable answers that message in an ``error`` reply
and changes nothing. A refusal carries a :class:`Code` beside its sentence: programs act on
the code, people read the sentence. Profiles and table rows are the checked values of
:mod:`exo_protocol.profile` (a profile is the list ``[a1, b1, a2, b2, a3, b3]`` on the wire).

Keys (``<id>`` = device id; D = daemon, S = PbBO service, P = panel):

=================================  ========  ==================  ================================
key                                who       kind                messages
=================================  ========  ==================  ================================
``exo/<id>/alive``                 D         liveliness token    (presence of the daemon)
``exo/<id>/telemetry``             D         publisher (drop)    ``telemetry``: batches of samples
``exo/<id>/status``                D         publisher           ``status``: state, faults, profile
``exo/<id>/table``                 D         publisher           ``table``: the profile table, on change
``exo/<id>/cmd/apply``             D         queryable           ``apply`` -> ``reply`` (a trial's id)
``exo/<id>/cmd/table``             D         queryable           ``table_get`` / ``table_set`` -> ``table``
``exo/<id>/cmd/state``             D         queryable           ``state_request`` -> ``reply``
``exo/<id>/cmd/estop``             D         queryable           ``estop`` -> ``reply``
``exo/<id>/cmd/trial``             D         queryable           ``trial_query`` -> ``trial_progress``
``exo/<id>/laptop/alive``          S         liveliness token    (presence of the laptop)
``exo/<id>/session/state``         S         publisher           ``session_state``
``exo/<id>/session/vote``          S         queryable           ``vote`` -> ``vote_ack``
``exo/<id>/session/control``       S         queryable           ``session_control`` -> ``reply``
``exo/<id>/gait``                  D         publisher           ``gait_events``: each leg's gait events
``exo/<id>/session/event``         S         publisher           ``session_event``: applied / vote / done
``exo/<id>/study/condition``       C         publisher           ``condition_mark``: a condition's start / end
``exo/<id>/hr``                    H         publisher           ``heart_rate``: one strap notification
=================================  ========  ==================  ================================

(C = the clinic's condition protocol, or anyone who marks conditions; H = the heart-rate
bridge, ``exo recording hr`` or ``exo recording run --hr``.) A recorder (``exo recording
run``) subscribes to every publisher above and writes one MCAP channel per stream.
"""

from __future__ import annotations

import enum
import json
import re
import unicodedata
from dataclasses import MISSING, dataclass
from typing import Any, ClassVar, TypeVar

from exo_protocol import schema
from exo_protocol.profile import Profile, TableRow
from exo_protocol.schema import field
from exo_protocol.torque_convention import DEFAULT_PROFILE_POSITIVE, PROFILE_POSITIVE

__all__ = ["Profile", "TableRow"]  # the values messages carry, re-exported with them

PROTOCOL_VERSION = 2
#: versions a recording may hold: their telemetry, status and session messages decode as this
#: version's (version 2 added ``code`` to refusals only)
RECORDED_VERSIONS = frozenset({1, 2})
MAX_MESSAGE_BYTES = 256 * 1024

# Bounds every decoder applies (and every encoder respects), so that no field can make a
# message grow without limit.
MAX_TEXT = 300  # characters of a reason, label, source, message or event
MAX_ID = 64  # characters of an id (vote id, device id)
MAX_TABLE_ROWS = 32  # speeds in a profile table
MAX_WEARERS = 256  # wearers with a table of their own on one exo (profiles.yaml, a table message)
MAX_EVENTS = 20  # events a status carries
MAX_TELEMETRY_ROWS = 4000  # samples in one telemetry batch
MAX_COLUMNS = 64
MAX_PAST = 2000  # past proposals in a session state (2 per optimization vote)
MAX_COUNT = 10**9  # any count or index
MAX_DEPTH = 16  # nesting of JSON arrays and objects (the deepest message needs 4)


class ProtocolError(schema.SchemaError):
    """A message that cannot be accepted; ``str()`` says why (``path: message``)."""


class Code(enum.StrEnum):
    """Why a command was refused, for programs (``Reply.code``, ``VoteAck.code``, ``Table.code``)."""

    BAD_REQUEST = "bad_request"  # does not decode, or breaks a rule of the message or of a value in it (the path says where)
    OUT_OF_BOUNDS = "out_of_bounds"  # a profile outside this exo's safe bounds or beyond its torque limit
    IN_FAULT = "in_fault"  # the exo is in fault: reset first
    LEASE_HELD = "lease_held"  # another session holds the exo (detail: holder, session_id, wearer)
    LEASE_LOST = "lease_lost"  # the lease token sent is not the lease in force (expired, released or taken over)
    WRONG_WEARER = "wrong_wearer"  # the session holding the exo is another wearer's
    NOT_FOUND = "not_found"  # nothing where the request points (a table row to delete)
    FULL = "full"  # the exo's table file could not hold the result (wearers, rows, bytes): nothing was changed
    NOT_READY = "not_ready"  # not yet: no session yet, an option not walked yet
    STALE = "stale"  # about a session or comparison that is not the current one, or one voted on already
    INTERNAL = "internal"  # the handler failed: not the request's fault


class Refused(ValueError):
    """A request refused on its merits: ``code`` for programs, ``str()`` for people, ``detail``
    (plain JSON values) for programs that tell people more (who holds the lease)."""

    def __init__(self, code: Code, message: str, **detail: Any) -> None:
        super().__init__(message)
        self.code = code
        self.detail = detail


def refusal(err: BaseException) -> Refused:
    """The refusal ``err`` stands for: a :class:`Refused` as it is; any other ``ValueError``
    (a :class:`ProtocolError` or a value's ``SchemaError`` among them) ``bad_request``; anything
    else ``internal``."""
    if isinstance(err, Refused):
        return err
    if isinstance(err, ValueError):
        return Refused(Code.BAD_REQUEST, str(err))
    return Refused(Code.INTERNAL, f"internal error: {type(err).__name__}: {err}")


def _check_outcome(ok: bool, code: Code | None) -> None:
    if ok and code is not None:
        raise ProtocolError("code", "only a refusal carries a code")
    if not ok and code is None:
        raise ProtocolError("code", "a refusal needs a code")


@dataclass(frozen=True)
class KeyExprs:
    """Every key expression of one device (``exo/<device_id>/...``)."""

    alive: str
    telemetry: str
    status: str
    table_state: str
    apply: str
    table: str
    state: str
    estop: str
    trial: str
    lease: str
    wearer: str
    laptop_alive: str
    session_state: str
    vote: str
    session_control: str
    gait: str
    session_event: str
    condition: str
    protocol_state: str
    heart_rate: str
    treadmill: str
    remote_telemetry: str
    recording: str


def device_id_problem(device_id: str) -> str | None:
    """Why ``device_id`` cannot name an exo in a key (``exo/<device_id>/...``), or None: 1 to
    ``MAX_ID`` letters, digits, '-' or '_' (no '/', no wildcard '*', which would ask every exo)."""
    if not device_id or len(device_id) > MAX_ID or not all(c.isalnum() or c in "-_" for c in device_id):
        return f"a device id is 1 to {MAX_ID} letters, digits, '-' or '_', got {device_id!r}"
    return None


def keys(device_id: str) -> KeyExprs:
    """All key expressions of one device."""
    b = f"exo/{device_id}"
    return KeyExprs(
        alive=f"{b}/alive",
        telemetry=f"{b}/telemetry",
        status=f"{b}/status",
        table_state=f"{b}/table",
        apply=f"{b}/cmd/apply",
        table=f"{b}/cmd/table",
        state=f"{b}/cmd/state",
        estop=f"{b}/cmd/estop",
        trial=f"{b}/cmd/trial",
        lease=f"{b}/cmd/lease",
        wearer=f"{b}/cmd/wearer",
        laptop_alive=f"{b}/laptop/alive",
        session_state=f"{b}/session/state",
        vote=f"{b}/session/vote",
        session_control=f"{b}/session/control",
        gait=f"{b}/gait",
        session_event=f"{b}/session/event",
        condition=f"{b}/study/condition",
        protocol_state=f"{b}/study/protocol",
        heart_rate=f"{b}/hr",
        treadmill=f"{b}/sim/treadmill",
        remote_telemetry=f"{b}/remote/telemetry",
        recording=f"{b}/cmd/recording",
    )


# --- messages ------------------------------------------------------------------------------
_REGISTRY: dict[str, type[Message]] = {}


@dataclass(frozen=True)
class Message:
    """Base of every message: ``TYPE`` names it on the wire; ``validate()`` checks across fields."""

    TYPE: ClassVar[str] = ""

    def __init_subclass__(cls, **kw: Any) -> None:
        super().__init_subclass__(**kw)
        if cls.TYPE:
            _REGISTRY[cls.TYPE] = cls

    def validate(self) -> None:
        """Cross-field rules (raise :class:`ProtocolError`)."""


def wearer_name(name: str) -> str:
    """``name`` as a wearer's name is stored: Unicode NFC ("é" typed as one character or as "e"
    and a combining accent are one name). Compare names with :func:`wearer_key`."""
    return unicodedata.normalize("NFC", name)


def wearer_key(name: str) -> str:
    """What two wearers' names are compared by: NFC, then case-folded ("Kim", "kim" and "KIM"
    are one wearer), then NFC again (case folding can undo it)."""
    return unicodedata.normalize("NFC", unicodedata.normalize("NFC", name).casefold())


def wearer_problem(name: object) -> str | None:
    """Why ``name`` cannot name a wearer (1 to 64 printable characters, also once NFC-normalized,
    no '/', no outer spaces), or None; '' is the default table's name (no wearer)."""
    if not isinstance(name, str):
        return f"expected a name, got {name!r}"
    stored = wearer_name(name)
    if len(name) > MAX_ID or len(stored) > MAX_ID:
        return f"a wearer's name has at most {MAX_ID} characters, got {max(len(name), len(stored))}"
    for text in (name, stored):
        if "/" in text or not text.isprintable() or text != text.strip():
            return f"a wearer's name cannot hold '/', control characters or outer spaces, got {name!r}"
    return None


def _params(default: Any = None) -> Any:
    return field(default, doc="[a1 %, b1 Nm, a2 %, b2 Nm, a3 %, b3 Nm]")


@dataclass(frozen=True)
class Apply(Message):
    """Which profile the daemon assists with: ``trial`` (fixed params), ``table`` (the selected
    wearer's, at the walking speed), ``transparent`` (zero interaction torque: the controller
    carries the exo's own inertia and friction, as in the paper's Assist Off) or ``off``
    (no motor torque). While a session holds the exo, ``lease`` must be its token."""

    TYPE: ClassVar[str] = "apply"
    mode: str = field(choices=("trial", "table", "transparent", "off"))
    params: Profile | None = _params()  # mode trial only
    label: str = field("", max_len=MAX_TEXT, doc='e.g. "session 3 comparison 4/25 option A" (shown in status)')
    lease: str = field("", max_len=MAX_ID, doc="the session lease's token ('' when no lease is held)")

    def validate(self) -> None:
        if self.mode == "trial" and self.params is None:
            raise ProtocolError("params", "a trial needs 6 numbers [a1, b1, a2, b2, a3, b3]")
        if self.mode != "trial" and self.params is not None:
            raise ProtocolError("params", "only for mode 'trial'")


@dataclass(frozen=True)
class TableGet(Message):
    """A wearer's table (``wearer``; None: the selected wearer's, '' the default table)."""

    TYPE: ClassVar[str] = "table_get"
    wearer: str | None = field(None, max_len=MAX_ID)

    def validate(self) -> None:
        why = None if self.wearer is None else wearer_problem(self.wearer)
        if why:
            raise ProtocolError("wearer", why)


@dataclass(frozen=True)
class TableSet(Message):
    """Set one speed's row (``speed_mps`` + ``params``) or replace every row (``rows``)."""

    TYPE: ClassVar[str] = "table_set"
    speed_mps: float | None = field(None, doc="m/s (checked as the row is made: :meth:`row`)")
    params: Profile | None = _params()
    rows: list[TableRow] | None = field(None, max_len=MAX_TABLE_ROWS)
    wearer: str = field("", max_len=MAX_ID, doc="whose table ('' the default table)")
    delete_speed_mps: float | None = field(None, doc="m/s: remove this speed's row instead")
    lease: str = field("", max_len=MAX_ID)

    def validate(self) -> None:
        why = wearer_problem(self.wearer)
        if why:
            raise ProtocolError("wearer", why)
        if self.delete_speed_mps is not None:
            if self.speed_mps is not None or self.params is not None or self.rows is not None:
                raise ProtocolError("", "table_set deletes a row or sets rows, not both")
            return
        one = self.speed_mps is not None or self.params is not None
        if self.rows is not None and not self.rows:
            raise ProtocolError("rows", "a table needs at least one row (remove a speed with delete_speed_mps)")
        if one == (self.rows is not None):
            raise ProtocolError("", "table_set needs either speed_mps and params, or rows")
        if one and (self.speed_mps is None or self.params is None):
            raise ProtocolError("", "table_set needs both speed_mps and params")

    def row(self) -> TableRow | None:
        """The one row this sets (``speed_mps`` + ``params``), or None (``rows``, or a deletion);
        ``SchemaError`` naming the field if the speed is not a table's."""
        if self.speed_mps is None or self.params is None:
            return None
        return TableRow(self.speed_mps, self.params)


@dataclass(frozen=True)
class Table(Message):
    TYPE: ClassVar[str] = "table"
    rows: list[TableRow] = field(max_len=MAX_TABLE_ROWS)
    wearer: str = field("", max_len=MAX_ID, shown=True, doc="whose table ('' the default)")
    wearers: list[str] = field([], max_len=MAX_WEARERS, shown=True, doc="every wearer with a table on this exo")
    ok: bool = True
    error: str = field("", max_len=4 * MAX_TEXT, shown=True)
    code: Code | None = field(None, doc="why it was refused (with ok false)")

    def validate(self) -> None:
        _check_outcome(self.ok, self.code)


@dataclass(frozen=True)
class WearerSelect(Message):
    """Make ``wearer``'s table the one assistance uses ('' the default table)."""

    TYPE: ClassVar[str] = "wearer_select"
    wearer: str = field(max_len=MAX_ID)
    lease: str = field("", max_len=MAX_ID)

    def validate(self) -> None:
        why = wearer_problem(self.wearer)
        if why:
            raise ProtocolError("wearer", why)


@dataclass(frozen=True)
class LeaseRequest(Message):
    """A session's hold on the exo: ``acquire`` (refused while another holds it, unless
    ``take_over``), ``renew`` or ``release`` (both with the ``token`` acquire gave)."""

    TYPE: ClassVar[str] = "lease_request"
    op: str = field(choices=("acquire", "renew", "release"))
    holder: str = field(max_len=MAX_TEXT, doc='who holds it, e.g. "laptop-3 (pid 1234)"')
    wearer: str = field("", max_len=MAX_ID)
    session_id: int = field(0, ge=0, le=MAX_COUNT)
    token: str = field("", max_len=MAX_ID)
    take_over: bool = False

    def validate(self) -> None:
        if self.op != "acquire" and not self.token:
            raise ProtocolError("token", f"'{self.op}' needs the token the lease was acquired with")


@dataclass(frozen=True)
class StateRequest(Message):
    TYPE: ClassVar[str] = "state_request"
    op: str = field(choices=("assist", "off", "reset"))


@dataclass(frozen=True)
class EStop(Message):
    TYPE: ClassVar[str] = "estop"
    reason: str = field("e-stop", max_len=MAX_TEXT)
    source: str = field("", max_len=MAX_ID)


#: Bytes of a recording in one chunk (base64 in the reply: about 88 KiB of the message's 256).
MAX_CHUNK_BYTES = 64 * 1024
RECORDING_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,126}\.mcap")


@dataclass(frozen=True)
class RecordingRequest(Message):
    """The exo's on-disk recordings (``cmd/recording``): ``list`` them (name, size in bytes,
    whether it is being written), ``info`` of one (its size and SHA-256), or a ``chunk`` of one:
    ``length`` bytes from ``offset``. ``name`` is a file name only (``walk-1.mcap``), never a path."""

    TYPE: ClassVar[str] = "recording_request"
    op: str = field(choices=("list", "info", "chunk"))
    name: str = field("", max_len=128)
    offset: int = field(0, ge=0, le=2**50)
    length: int = field(MAX_CHUNK_BYTES, ge=1, le=MAX_CHUNK_BYTES)

    def validate(self) -> None:
        if self.op == "list":
            if self.name:
                raise ProtocolError("name", "'list' takes no name")
        elif not RECORDING_NAME.fullmatch(self.name):
            raise ProtocolError(
                "name", f"{self.name!r} is not a recording's file name (letters, digits, . _ - ending in .mcap; no folders)"
            )


@dataclass(frozen=True)
class Reply(Message):
    """Answer of every command queryable: ``ok``, or the reason it was refused in ``error`` and its ``code``."""

    TYPE: ClassVar[str] = "reply"
    ok: bool = field()
    error: str = field("", max_len=4 * MAX_TEXT, shown=True)
    detail: dict[str, Any] = field({}, max_len=32)
    code: Code | None = field(None, doc="why it was refused (with ok false)")

    def validate(self) -> None:
        _check_outcome(self.ok, self.code)


TELEMETRY_COLUMNS = [
    "t",  # s, daemon clock
    "phase",  # %, left leg
    "cycle_time",  # s
    "speed",  # m/s, estimate
    "q_l", "q_r",  # rad
    # Every torque and angle is in the joint convention, flexion + (exo_protocol.torque_convention);
    # a torque in the profile's convention is torque_convention.to_profile(tau, Telemetry.profile_positive).
    "tau_d_l", "tau_d_r",  # Nm, desired interaction torque
    "tau_hat_l", "tau_hat_r",  # Nm, NDOB estimate
    "u_l", "u_r",  # Nm, motor torque command
    "i_l", "i_r",  # A, motor current
    "temp_l", "temp_r",  # degC
    "tau_true_l", "tau_true_r",  # Nm, simulation truth (None on hardware)
    "speed_true",  # m/s, simulation truth (None on hardware)
    "qd_l", "qd_r",  # rad/s, joint velocity
]  # fmt: skip


@dataclass(frozen=True)
class Telemetry(Message):
    """A batch of samples; ``columns`` names the entries of each row (see ``TELEMETRY_COLUMNS``).

    Angles, velocities and torques are in the joint convention (flexion +, so ``tau * qd`` in W
    is the power the exo puts into the hip); ``profile_positive`` is the daemon's
    ``control.profile_positive``, what a reader needs to draw a torque over a profile curve
    (:func:`exo_protocol.torque_convention.to_profile`)."""

    TYPE: ClassVar[str] = "telemetry"
    columns: list[str] = field(max_len=MAX_COLUMNS)
    rows: list[list[float | None]] = field(max_len=MAX_TELEMETRY_ROWS)
    dropped: int = field(0, ge=0, le=MAX_COUNT, doc="samples the daemon dropped since the previous batch (slow network)")
    clock_t: float | None = field(None, doc="s, the daemon clock when the batch was sent (pairs with clock_wall)")
    clock_wall: float | None = field(None, doc="s since the Unix epoch, the daemon's wall clock read beside clock_t")
    profile_positive: str = field(
        DEFAULT_PROFILE_POSITIVE,
        choices=PROFILE_POSITIVE,
        doc="the hip direction of a positive profile torque (the daemon's control.profile_positive)",
    )

    def validate(self) -> None:
        if len(set(self.columns)) != len(self.columns):
            raise ProtocolError("columns", "names a column twice")
        n = len(self.columns)
        for i, r in enumerate(self.rows):
            if len(r) != n:
                raise ProtocolError(f"rows[{i}]", f"has {len(r)} entries, but columns name {n}")


@dataclass(frozen=True)
class Status(Message):
    """What a daemon says of itself, a few times a second.

    Anyone on the network can publish one, so its texts are taken as shown text
    (:func:`exo_protocol.schema.shown_text`: no control character, escape sequence or bidi
    override reaches a terminal, a page or a log through any reader), and ``device_id`` must
    be a device id (:func:`device_id_problem`)."""

    TYPE: ClassVar[str] = "status"
    device_id: str = field(max_len=MAX_ID)
    state: str = field(choices=("off", "assist", "fault"))
    faults: list[str] = field(max_len=MAX_EVENTS, shown=True)
    mode: str = field(choices=("off", "table", "trial", "transparent"))
    params: Profile | None = _params(MISSING)  # the active profile (trial, or the table at the present speed)
    label: str = field(max_len=MAX_TEXT, shown=True)
    strides: int = field(ge=0, le=MAX_COUNT, doc="gait cycles completed (left leg), for trials measured in strides")
    speed: float | None = field(doc="m/s, estimate")
    t: float = field(doc="s, daemon clock")
    laptop_present: bool = field()
    events: list[str] = field([], max_len=MAX_EVENTS, shown=True, doc="the last few notable events, newest last")
    trial_id: str = field("", max_len=MAX_ID, shown=True, doc="the applied trial's id ('' unless mode is trial)")
    trial_strides: int = field(0, ge=0, le=MAX_COUNT, doc="strides walked with assistance on the applied trial")
    warnings: list[str] = field([], max_len=MAX_EVENTS, shown=True, doc="problems that last (a config file that did not load), until fixed")
    wearer: str = field("", max_len=MAX_ID, shown=True, doc="the selected wearer, whose table assists ('' the default table)")
    lease_holder: str = field("", max_len=MAX_TEXT, shown=True, doc="who holds the exo for a session ('' nobody)")
    lease_session: int = field(0, ge=0, le=MAX_COUNT)
    lease_wearer: str = field("", max_len=MAX_ID, shown=True)
    fault_counts: list[int] = field([], max_len=MAX_EVENTS, doc="how many times each of faults began, in the same order ([]: not said)")
    cycle_time: float | None = field(None, doc="s, the gait cycle (cadence: 120 / cycle_time steps/min); None: not walking")
    pid: int = field(0, ge=0, le=MAX_COUNT, doc="the daemon's process id (0: not said)")
    started: float = field(0.0, ge=0, doc="s since the Unix epoch when this daemon process started (0: not said)")

    def validate(self) -> None:
        if why := device_id_problem(self.device_id):
            raise ProtocolError("device_id", why)
        if self.fault_counts and len(self.fault_counts) != len(self.faults):
            raise ProtocolError("fault_counts", f"has {len(self.fault_counts)} entries, but faults has {len(self.faults)}")
        if any(not isinstance(n, int) or n < 1 or n > MAX_COUNT for n in self.fault_counts):
            raise ProtocolError("fault_counts", f"expected counts from 1 to {MAX_COUNT}")
        for name, items in (("faults", self.faults), ("events", self.events), ("warnings", self.warnings)):
            for i, text in enumerate(items):
                if len(text) > MAX_TEXT:
                    raise ProtocolError(f"{name}[{i}]", f"expected at most {MAX_TEXT} characters, got {len(text)}")


@dataclass(frozen=True)
class TreadmillSet(Message):
    """The simulated exo only (``exo daemon sim``): the simulated treadmill's new speed; the
    simulated wearer follows it within a few strides. A real exo does not answer."""

    TYPE: ClassVar[str] = "treadmill_set"
    speed_mps: float = field(gt=0, le=3.0, doc="m/s")


@dataclass(frozen=True)
class TrialQuery(Message):
    """Ask the daemon how far the wearer has walked on trial ``trial_id`` (from an ``apply`` reply)."""

    TYPE: ClassVar[str] = "trial_query"
    trial_id: str = field(max_len=MAX_ID)


@dataclass(frozen=True)
class TrialProgress(Message):
    """The daemon's word on a trial: still applied or not, and the strides walked on it with
    assistance on (a stride counts when the left leg's gait cycle completes in ``assist``)."""

    TYPE: ClassVar[str] = "trial_progress"
    trial_id: str = field(max_len=MAX_ID)
    applied: bool = field()
    strides: int = field(ge=0, le=MAX_COUNT)
    elapsed_s: float = field(ge=0, doc="s since the trial was applied (daemon clock)")
    why: str = field("", max_len=MAX_TEXT, shown=True, doc="why it is no longer applied (laptop lost, replaced, fault)")
    ended_by: str = field(
        "", choices=("", "replaced", "mode", "off", "laptop_lost", "fault"),
        doc="what ended it: another trial, another mode applied, assistance turned off, the laptop lost, a fault",
    )  # fmt: skip
    speed_mps: float | None = field(None, doc="m/s, the daemon's walking-speed estimate now")
    state: str = field("", choices=("", "off", "assist", "fault"), doc="the exo's state now ('' from a daemon that does not say)")


@dataclass(frozen=True)
class Vote(Message):
    """A wearer's vote on the current pair. ``vote_id`` makes a repeated vote harmless."""

    TYPE: ClassVar[str] = "vote"
    vote_id: str = field(max_len=MAX_ID)
    session_id: int = field(ge=0, le=MAX_COUNT)
    iteration: int = field(ge=0, le=MAX_COUNT, doc="0-based index of the comparison voted on")
    choice: str = field(choices=("A", "B", "none"))

    def validate(self) -> None:
        if not self.vote_id:
            raise ProtocolError("vote_id", f"expected 1 to {MAX_ID} characters")


@dataclass(frozen=True)
class VoteAck(Message):
    TYPE: ClassVar[str] = "vote_ack"
    ok: bool = field()
    stored: bool = False
    duplicate: bool = False
    error: str = field("", max_len=4 * MAX_TEXT, shown=True)
    code: Code | None = field(None, doc="why it was refused (with ok false)")

    def validate(self) -> None:
        _check_outcome(self.ok, self.code)


@dataclass(frozen=True)
class SessionControl(Message):
    """``try`` A or B again (option ``A``/``B``), ``next`` (skip the rest of a trial), ``pause``
    (option ``table`` or ``off``: what assists meanwhile) or ``resume`` (the same pair, the
    option walked again from its start)."""

    TYPE: ClassVar[str] = "session_control"
    op: str = field(choices=("try", "next", "pause", "resume"))
    option: str = field("", choices=("", "A", "B", "table", "off"))

    def validate(self) -> None:
        if self.op == "try" and self.option not in ("A", "B"):
            raise ProtocolError("option", "'try' needs option 'A' or 'B'")
        if self.op == "pause" and self.option not in ("", "table", "off"):
            raise ProtocolError("option", "'pause' takes option 'table' or 'off'")


@dataclass(frozen=True)
class SessionState(Message):
    TYPE: ClassVar[str] = "session_state"
    session_id: int = field(ge=0, le=MAX_COUNT)
    wearer: str = field(max_len=100, shown=True)
    speed_mps: float = field(doc="m/s")
    phase: str = field(max_len=MAX_ID, doc="starting / trial_A / trial_B / vote / paused / break / done / stopped (ended before its end)")
    iteration: int = field(ge=0, le=MAX_COUNT, doc="0-based comparison index (optimization then validation)")
    total: int = field(ge=0, le=MAX_COUNT, doc="optimization votes + validation pairs")
    votes_stored: int = field(ge=0, le=MAX_COUNT)
    option_a: Profile | None = _params()
    option_b: Profile | None = _params()
    past: list[Profile] = field([], max_len=MAX_PAST, doc="every proposal so far (Fig. 5a)")
    validation: bool = False  # blind: nothing tells which option is the optimized one
    va: float | None = None
    best: Profile | None = _params()
    message: str = field("", max_len=MAX_TEXT, shown=True)
    stopping: str = field(
        "", max_len=MAX_TEXT, doc="the stopping rule: 'likely done in about N comparisons' while the votes go on, then why they ended"
    )
    walked: list[str] = field([], max_len=2, doc="options of this comparison the daemon confirmed walked: a vote needs both")
    strides_walked: int = field(0, ge=0, le=MAX_COUNT, doc="strides the daemon confirmed on the option applied now")
    strides_needed: int = field(0, ge=0, le=MAX_COUNT, doc="strides the option applied now needs (settle + trial)")
    strides_settle: int = field(0, ge=0, le=MAX_COUNT, doc="of strides_needed, the first ones after a switch, not judged")
    walking_s: float = field(0.0, ge=0, doc="s walked since the last break")
    walking_budget_s: float = field(0.0, ge=0, doc="s of walking before a break is due (0: no breaks)")
    break_remaining_s: float | None = field(None, ge=0, doc="s left of the break now under way")


@dataclass(frozen=True)
class GaitEvent:
    """One leg's gait event: its hip angle crossed the reference downwards (``phase_pct`` of the cycle)."""

    leg: str = field(choices=("left", "right"))
    t: float = field(doc="s, daemon clock of the tick the event fell on")
    cycle_time: float | None = field(doc="s, the cycle this event completed (None for a leg's first event)")
    phase_pct: float = field(ge=0, lt=100, doc="%, the gait phase an event marks (gait.event_phase_pct; 0 = heel strike)")
    n: int = field(ge=0, le=MAX_COUNT, doc="cycles the leg has completed")


@dataclass(frozen=True)
class GaitEvents(Message):
    """The gait events since the previous message (the daemon sees every tick, telemetry only every few)."""

    TYPE: ClassVar[str] = "gait_events"
    events: list[GaitEvent] = field(max_len=MAX_EVENTS)
    clock_t: float | None = field(None, doc="s, the daemon clock when sent (pairs with clock_wall)")
    clock_wall: float | None = field(None, doc="s since the Unix epoch, read beside clock_t")


@dataclass(frozen=True)
class SessionEvent(Message):
    """What a preference session did: a trial ``applied``, a ``vote`` stored, the session ``done``.

    Blind validation stays blind: ``validation`` says a comparison is a validation pair, never
    which option is the optimized one (the session store keeps that).
    """

    TYPE: ClassVar[str] = "session_event"
    kind: str = field(choices=("applied", "vote", "done"))
    session_id: int = field(ge=0, le=MAX_COUNT)
    wearer: str = field(max_len=100, shown=True)
    speed_mps: float = field(doc="m/s, the session's speed")
    iteration: int = field(ge=0, le=MAX_COUNT, doc="0-based comparison index")
    validation: bool = False
    option: str = field("", choices=("", "A", "B"), doc="applied: which option")
    params: Profile | None = _params()  # applied: the option's parameters; done: the recommendation
    choice: str = field("", choices=("", "A", "B", "none"), doc="vote: the wearer's choice")
    va: float | None = field(None, ge=0, le=1, doc="done: validation accuracy")
    t_wall: float = field(0.0, doc="s since the Unix epoch, when it happened")


#: The paper's three conditions; a protocol may mark others (any name up to MAX_ID characters).
CONDITIONS = ("No Exo", "Assist Off", "Assist On")


@dataclass(frozen=True)
class ConditionMark(Message):
    """The start or end of a timed condition of a study protocol (the clinic's ``exo protocol run``)."""

    TYPE: ClassVar[str] = "condition_mark"
    condition: str = field(max_len=MAX_ID, shown=True, doc='e.g. "No Exo", "Assist Off", "Assist On"')
    edge: str = field(choices=("start", "end"))
    t_wall: float = field(doc="s since the Unix epoch, when the condition started or ended")
    wearer: str = field("", max_len=100, shown=True)
    speed_mps: float | None = field(None, ge=0, le=5, doc="m/s, the treadmill speed (None: overground)")
    label: str = field("", max_len=MAX_TEXT, shown=True, doc='free text, e.g. "trial 2 of 3"')
    planned_s: float | None = field(None, gt=0, le=86400, doc="s, the planned duration (start marks)")

    def validate(self) -> None:
        if not self.condition.strip():
            raise ProtocolError("condition", "a condition needs a name")


@dataclass(frozen=True)
class ProtocolState(Message):
    """Where a study protocol of timed conditions is (``exo protocol run``), for the panel."""

    TYPE: ClassVar[str] = "protocol_state"
    wearer: str = field(max_len=MAX_ID, shown=True)
    index: int = field(ge=0, le=MAX_COUNT, doc="0-based condition now")
    total: int = field(ge=0, le=MAX_COUNT)
    condition: str = field(max_len=MAX_ID, shown=True)
    mode: str = field(choices=("none", "transparent", "table", "off"))
    duration_s: float = field(ge=0)
    remaining_s: float = field(ge=0)
    phase: str = field(choices=("waiting", "running", "done", "stopped"))
    speed_mps: float | None = field(None, ge=0, le=5)
    message: str = field("", max_len=MAX_TEXT, shown=True)


@dataclass(frozen=True)
class HeartRate(Message):
    """One notification of a Bluetooth heart-rate strap (Heart Rate Measurement, 0x2A37), decoded."""

    TYPE: ClassVar[str] = "heart_rate"
    bpm: int = field(ge=0, le=65535, doc="beats per minute")
    t_wall: float = field(doc="s since the Unix epoch, when the notification arrived")
    contact: bool | None = field(None, doc="skin contact; None when the strap does not report it")
    energy_kj: int | None = field(None, ge=0, le=65535, doc="kJ expended since the strap's reset, when sent")
    rr_s: list[float] = field([], max_len=32, ge=0, le=64, doc="s, RR intervals in this notification")
    sensor: str = field("", max_len=MAX_ID, shown=True, doc="the strap's address or name")
    raw: str = field("", max_len=512, doc="the characteristic's bytes as sent, in hex (to re-check the decoding)")


# --- encoding ------------------------------------------------------------------------------
def encode(msg: Message, validate: bool = True) -> bytes:
    """The JSON bytes of ``msg``; :class:`ProtocolError` if it breaks its own rules or the size limit.

    A message is checked by the same rules as on decode, so a side never publishes what the
    other would refuse. ``validate=False`` skips that walk for a message built field by
    field from values of known type (the daemon's telemetry batches, 30 a second); the size
    limit is checked always.
    """
    data = {"v": PROTOCOL_VERSION, "type": msg.TYPE} | schema.to_dict(msg)
    if validate:
        schema.build(type(msg), {k: v for k, v in data.items() if k not in ("v", "type")}, msg.TYPE, ProtocolError)
    try:
        raw = json.dumps(data, separators=(",", ":"), allow_nan=False).encode()
    except ValueError as err:  # NaN or infinity
        raise ProtocolError(msg.TYPE, f"cannot encode: {err}") from None
    if len(raw) > MAX_MESSAGE_BYTES:
        raise ProtocolError(msg.TYPE, f"message too large: {len(raw)} bytes > {MAX_MESSAGE_BYTES}")
    return raw


def _refuse_constant(name: str) -> None:
    raise ValueError(f"{name} is not a number this protocol accepts")


_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)
_BRACKET = re.compile(rb"[\[\]{}]")


def _nested_deeper_than(raw: bytes, limit: int) -> bool:
    """Whether the JSON text nests arrays/objects deeper than ``limit``, found before parsing
    (the parser would otherwise recurse until Python's recursion limit)."""
    if raw.count(b"[") + raw.count(b"{") <= limit:
        return False
    depth = 0
    for m in _BRACKET.finditer(_JSON_STRING.sub(b'""', raw)):
        depth += 1 if m[0] in b"[{" else -1
        if depth > limit:
            return True
    return False


def decode(
    payload: bytes | bytearray | memoryview | None,
    expect: type[Message] | tuple[type[Message], ...] | None = None,
    versions: frozenset[int] = frozenset({PROTOCOL_VERSION}),
) -> Message:
    """Parse and validate one message; raise :class:`ProtocolError` saying why not.

    Any input gives either a message or a ProtocolError: invalid UTF-8 or JSON, JSON nested
    too deeply, integers too large, wrong version (an integer of ``versions``), unknown type,
    unknown, missing or mistyped fields, non-finite numbers, oversized fields or payloads.
    ``versions``: the protocol versions accepted (a live peer: this one only; a recording's
    reader: :data:`RECORDED_VERSIONS`).
    """
    if payload is None:
        raise ProtocolError("", "empty payload: expected a JSON message")
    raw = bytes(payload)
    if len(raw) > MAX_MESSAGE_BYTES:
        raise ProtocolError("", f"message too large: {len(raw)} bytes > {MAX_MESSAGE_BYTES}")
    if _nested_deeper_than(raw, MAX_DEPTH):
        raise ProtocolError("", f"not a JSON message: nested too deeply (more than {MAX_DEPTH} levels)")
    try:
        data = json.loads(raw.decode("utf-8"), parse_constant=_refuse_constant)
    except (UnicodeDecodeError, ValueError) as err:  # includes an integer of more than 4300 digits
        raise ProtocolError("", f"not a JSON message: {str(err)[:200]}") from None
    except RecursionError:
        raise ProtocolError("", "not a JSON message: nested too deeply") from None
    if not isinstance(data, dict):
        raise ProtocolError("", "a message must be a JSON object")
    version = data.pop("v", None)
    if type(version) is not int or version not in versions:
        raise ProtocolError("v", f"protocol version {schema._short(version)} not supported (this side speaks {PROTOCOL_VERSION})")
    mtype = data.pop("type", None)
    cls = _REGISTRY.get(mtype) if isinstance(mtype, str) else None
    if cls is None:
        raise ProtocolError("type", f"unknown message type {schema._short(mtype)}")
    if expect is not None and not issubclass(cls, expect):
        want = expect if isinstance(expect, tuple) else (expect,)
        raise ProtocolError("type", f"expected a {' or '.join(c.TYPE for c in want)} message here, got {mtype!r}")
    return schema.build(cls, data, mtype, ProtocolError)


M = TypeVar("M", bound=Message)


def decode_as(payload: bytes | bytearray | memoryview | None, cls: type[M]) -> M:
    """:func:`decode` expecting exactly one message class, typed as it (``ProtocolError`` if not)."""
    msg = decode(payload, cls)
    if not isinstance(msg, cls):  # decode already refuses other types: a guard for the type checker
        raise ProtocolError("type", f"expected a {cls.TYPE} message")
    return msg


def error_reply(err: BaseException, kind: type[Reply] | type[VoteAck] = Reply) -> bytes:
    """The refusal ``err`` stands for (:func:`refusal`) as a ``kind`` message: its code, its
    sentence cut to the field's limit and, in a :class:`Reply`, its detail."""
    why = refusal(err)
    text = str(why)
    if len(text) > 4 * MAX_TEXT:
        text = text[: 4 * MAX_TEXT - 3] + "..."
    if kind is VoteAck:
        return encode(VoteAck(ok=False, error=text, code=why.code))
    return encode(Reply(ok=False, error=text, code=why.code, detail=why.detail))


def ok_reply(**detail: Any) -> bytes:
    return encode(Reply(ok=True, detail=detail))

"""What the panel knows, filled from Zenoh callbacks: telemetry windows, the latest messages, presence.

Every message is kept with the panel's own arrival time (``time.monotonic()``), never the
sender's clock: the age of a value is how long ago this panel last heard it, which is what a
clinician needs to judge a frozen number. :meth:`PanelData.snapshot` copies it all under the
lock for one refresh.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from exo_protocol import wire
from exo_protocol.torque_convention import DEFAULT_PROFILE_POSITIVE

COL = {c: i for i, c in enumerate(wire.TELEMETRY_COLUMNS)}


def thin_rows(rows: np.ndarray, max_rows: int) -> np.ndarray:
    """Every k-th row, ending on the newest, so at most ``max_rows`` remain (k the smallest that
    does it). A plot is a few hundred pixels wide: 4 s of 200 samples/s telemetry is twice
    that, and halving it halves what each update carries to a remote observer over Wi-Fi
    (``exo bench panel --plot-points`` measures what it does to the browsers)."""
    n = len(rows)
    if max_rows < 1:
        raise ValueError(f"max_rows must be >= 1, got {max_rows}")
    if n <= max_rows:
        return rows
    k = -(-n // max_rows)
    return rows[(n - 1) % k :: k]


def batch_array(columns: list[str], rows: list[list[float | None]]) -> np.ndarray:
    """A telemetry batch as floats in this panel's column order (:data:`COL`), None as NaN.

    Columns are taken by name, so a daemon that sends them in another order or adds some
    is drawn right; a column of ours it does not send is NaN (not drawn). ValueError if it
    sends no time column ``t``, which every plot needs. The rows must each have one entry
    per column (``wire.Telemetry.validate`` refuses a batch where they do not).
    """
    if "t" not in columns:
        raise ValueError("telemetry without a 't' column cannot be plotted")
    src = np.array(rows, dtype=np.float64).reshape(len(rows), len(columns))  # None -> nan
    out = np.full((len(rows), len(COL)), np.nan)
    for name, j in COL.items():
        if name in columns:
            out[:, j] = src[:, columns.index(name)]
    return out


def join_batches(batches: list[np.ndarray], window_rows: int) -> np.ndarray:
    """The newest ``window_rows`` rows of ``batches`` (oldest first) as one array."""
    if not batches:
        return np.zeros((0, len(COL)))
    return np.concatenate(batches)[-window_rows:]


@dataclass(frozen=True)
class Heard:
    """A message and when this panel received it (``time.monotonic()``)."""

    msg: wire.Message
    at: float


@dataclass(frozen=True)
class Presence:
    """A liveliness token as this panel sees it: present or not, since when (None: never seen)."""

    present: bool = False
    since: float | None = None


@dataclass(frozen=True)
class Snapshot:
    """Everything one refresh draws, copied under :attr:`PanelData.lock` (``now`` is monotonic)."""

    now: float
    batches: tuple[np.ndarray, ...]
    telemetry_at: float | None
    telemetry_version: int
    profile_positive: str = DEFAULT_PROFILE_POSITIVE  # the latest batch's (wire.Telemetry.profile_positive)
    status: wire.Status | None = None
    status_at: float | None = None
    table: wire.Table | None = None
    table_at: float | None = None
    session: wire.SessionState | None = None
    session_at: float | None = None
    protocol: wire.ProtocolState | None = None
    protocol_at: float | None = None
    heart: wire.HeartRate | None = None
    heart_at: float | None = None
    exo: Presence = field(default_factory=Presence)
    service: Presence = field(default_factory=Presence)
    # When this panel first heard the daemon process it hears now, if it heard another before
    # (a restart: another pid or start time in its status); None while it heard only one.
    restarted_at: float | None = None
    event_at: float | None = None  # when this panel first heard the status's latest event

    def age(self, at: float | None) -> float | None:
        """Seconds since ``at`` (None when never)."""
        return None if at is None else max(0.0, self.now - at)


class PanelData:
    """What the panel knows, filled from Zenoh callbacks (thread-safe).

    Telemetry is kept as the arrays of its batches (each converted once, on arrival), the
    oldest dropped while the rest still hold ``window_rows``: a push joins them instead of
    converting every buffered row again. Every other input keeps its latest valid message
    with its arrival time.
    """

    LATEST = ("status", "table", "session", "protocol", "heart")

    def __init__(self, window_rows: int) -> None:
        self.lock = threading.Lock()
        self.window_rows = window_rows
        self.changed = threading.Event()  # set on every change: the refresh pushes as data arrives
        self.version = 0  # bumps on every change
        self.telemetry_version = 0  # bumps on every telemetry batch (and when another exo is opened)
        self.forget()

    def forget(self) -> None:
        """Everything heard so far, gone (another exo is opened); call with ``lock`` held. The
        version goes on counting, so a refresh sees the change."""
        self.batches: deque[np.ndarray] = deque()
        self.n_rows = 0
        self.telemetry_at: float | None = None
        self.telemetry_version += 1  # the plots are redrawn, empty
        self.profile_positive = DEFAULT_PROFILE_POSITIVE  # how the torque columns map to the profile's convention
        self.latest: dict[str, Heard] = {}
        self.exo = Presence()
        self.service = Presence()
        self.daemon_run: tuple[int, float] | None = None  # (pid, start time) of the daemon heard now
        self.restarted_at: float | None = None
        self.event: str | None = None  # the daemon's latest event, and when this panel first heard it
        self.event_at: float | None = None
        self.samples_received = 0
        self.bump()

    # Short names the tests and the actions read (under ``lock``).
    @property
    def status(self) -> wire.Status | None:
        h = self.latest.get("status")
        return h.msg if h is not None else None  # type: ignore[return-value]

    @property
    def session(self) -> wire.SessionState | None:
        h = self.latest.get("session")
        return h.msg if h is not None else None  # type: ignore[return-value]

    @property
    def table(self) -> wire.Table | None:
        h = self.latest.get("table")
        return h.msg if h is not None else None  # type: ignore[return-value]

    @property
    def exo_online(self) -> bool:
        return self.exo.present

    def bump(self) -> None:
        """Something changed (call with ``lock`` held)."""
        self.version += 1
        self.changed.set()

    def add_rows(self, batch: np.ndarray, at: float | None = None, profile_positive: str | None = None) -> None:
        """Keep ``batch`` (rows in :data:`COL` order, torques flexion +), dropping batches no
        longer needed for the newest ``window_rows`` rows (call with ``lock`` held).
        ``profile_positive``: the batch's :attr:`exo_protocol.wire.Telemetry.profile_positive`."""
        if not len(batch):
            return
        if profile_positive is not None:
            self.profile_positive = profile_positive
        self.batches.append(batch)
        self.n_rows += len(batch)
        while self.n_rows - len(self.batches[0]) >= self.window_rows:
            self.n_rows -= len(self.batches.popleft())
        self.samples_received += len(batch)
        self.telemetry_at = at
        self.telemetry_version += 1
        self.bump()

    def keep(self, name: str, msg: wire.Message, at: float) -> None:
        """The latest ``name`` message (one of :attr:`LATEST`), heard at ``at`` (with ``lock`` held)."""
        if name not in self.LATEST:
            raise KeyError(name)
        if isinstance(msg, wire.Status) and msg.started > 0:
            run = (msg.pid, msg.started)
            if self.daemon_run is not None and run != self.daemon_run:
                self.restarted_at = at
            self.daemon_run = run
        if isinstance(msg, wire.Status):
            event = msg.events[-1] if msg.events else None
            if event != self.event:
                self.event, self.event_at = event, at if event is not None else None
        self.latest[name] = Heard(msg, at)
        self.bump()

    def rows(self) -> np.ndarray:
        """The newest ``window_rows`` rows, oldest first (call with ``lock`` held)."""
        return join_batches(list(self.batches), self.window_rows)

    def snapshot(self, now: float) -> Snapshot:
        """A copy of everything for one refresh (call with ``lock`` held; the arrays are shared,
        never written after arrival)."""
        kw: dict[str, object] = {}
        for name in self.LATEST:
            h = self.latest.get(name)
            kw[name] = h.msg if h else None
            kw[f"{name}_at"] = h.at if h else None
        return Snapshot(
            now=now,
            batches=tuple(self.batches),
            telemetry_at=self.telemetry_at,
            telemetry_version=self.telemetry_version,
            profile_positive=self.profile_positive,
            exo=self.exo,
            service=self.service,
            restarted_at=self.restarted_at,
            event_at=self.event_at,
            **kw,  # type: ignore[arg-type]
        )

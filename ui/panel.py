"""The viser web panel: live torque curves, the A/B vote, remote monitoring.

Two web servers in one process, fed by the same Zenoh subscriptions:

* the **experimenter / wearer panel** (``--port``, default 8080): live plots, the current
  pair, Try A / Try B, Prefer A / Prefer B / No preference, e-stop and reset;
* the **observer view** (``--observer-port``, default 8081): the same live plots, session
  progress and table, but no button that votes, applies a profile or stops the exo: those
  controls do not exist on that server at all, so exposing its port cannot command the exo.

Votes travel over Zenoh to the PbBO service (``session/vote``); the clicking browser is
notified when the vote is stored (or why it was refused). During blind validation the two
options are drawn and labelled alike: nothing tells which one is the optimized profile.
The GUI of a server is shared by every browser on it (one wearer, many screens).
"""

from __future__ import annotations

import logging
import math
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser
import zenoh

from shared import wire
from shared.profile_curve import torque_curves
from shared.zenoh_guard import subscriber
from shared.zenoh_session import close_session, open_zenoh, set_up_or_close

log = logging.getLogger("exo.panel")
PHASE = np.linspace(0.0, 100.0, 201).astype(np.float32)
MAX_PAST = 60  # past proposals drawn (the latest)
OFFSCREEN = -1000.0  # Nm, far below the profile plot's fixed range
COL = {c: i for i, c in enumerate(wire.TELEMETRY_COLUMNS)}


def _f32(*arrays: Any) -> tuple[Any, ...]:
    """Plot data as float32: half the bytes of float64 to every browser (viser's stub names
    float64, but sends whatever dtype it is given)."""
    return tuple(np.asarray(a, dtype=np.float32) for a in arrays)


class PortBusy(RuntimeError):
    pass


@dataclass
class PanelSettings:
    device_id: str = "exo1"
    connect: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    host: str = "127.0.0.1"
    port: int = 8080
    observer_port: int | None = 8081
    update_hz: float = 40.0  # pushes only when data changed: telemetry arrives at 30 batches/s
    window_s: float = 4.0  # live plots show the last few gait cycles
    plot_points: int = 400  # at most this many samples per live-plot series (every k-th, the newest always)
    zenoh_config: str | None = None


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
    per column (``wire.Telemetry.check`` refuses a batch where they do not).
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


class PanelData:
    """What the panel knows, filled from Zenoh callbacks (thread-safe).

    Telemetry is kept as the arrays of its batches (each converted once, on arrival), the
    oldest dropped while the rest still hold ``window_rows``: a push joins them instead of
    converting every buffered row again.
    """

    def __init__(self, window_rows: int) -> None:
        self.lock = threading.Lock()
        self.window_rows = window_rows
        self.batches: deque[np.ndarray] = deque()
        self.n_rows = 0
        self.status: wire.Status | None = None
        self.table: wire.Table | None = None
        self.session: wire.SessionState | None = None
        self.exo_online = False
        self.samples_received = 0
        self.version = 0  # bumps on every change
        self.changed = threading.Event()  # set on every change: the refresh pushes as data arrives

    def bump(self) -> None:
        """Something changed (call with ``lock`` held)."""
        self.version += 1
        self.changed.set()

    def add_rows(self, batch: np.ndarray) -> None:
        """Keep ``batch`` (rows in :data:`COL` order), dropping batches no longer needed for
        the newest ``window_rows`` rows (call with ``lock`` held)."""
        if not len(batch):
            return
        self.batches.append(batch)
        self.n_rows += len(batch)
        while self.n_rows - len(self.batches[0]) >= self.window_rows:
            self.n_rows -= len(self.batches.popleft())
        self.samples_received += len(batch)
        self.bump()

    def rows(self) -> np.ndarray:
        """The newest ``window_rows`` rows, oldest first (call with ``lock`` held)."""
        return join_batches(list(self.batches), self.window_rows)


class _View:
    """The GUI of one server (experimenter or observer)."""

    def __init__(self, panel: Panel, server: viser.ViserServer, controls: bool) -> None:
        self.panel = panel
        self.server = server
        self.controls = controls
        gui = server.gui
        gui.configure_theme(control_width="large", dark_mode=False, show_logo=False)
        title = "exo-pbbo panel" if controls else "exo-pbbo observer (read-only)"
        self.header = gui.add_markdown(f"## {title}")
        self.banner = gui.add_markdown("**Exo offline**: waiting for the daemon ...")
        tabs = gui.add_tab_group()
        live = tabs.add_tab("Live")
        with live:
            self.status_md = gui.add_markdown("")
            n = 1
            empty = np.zeros(n, dtype=np.float32)
            self.torque = {}
            for leg, label in (("l", "left"), ("r", "right")):
                self.torque[leg] = gui.add_uplot(
                    data=(empty, empty, empty, empty),
                    series=(
                        {"label": "t (s)"},
                        {"label": "desired Nm", "stroke": "black", "width": 2},
                        {"label": "estimated Nm", "stroke": "#1f77b4", "width": 1.5},
                        {"label": "motor Nm", "stroke": "#ff7f0e", "width": 1},
                    ),
                    title=f"{label} hip: interaction torque",
                    scales={"x": {"time": False}},
                    aspect=2.2,
                )
            # uPlot's scales break on NaN, so the "now" marker is a points-only series whose
            # other points lie far outside the fixed y range.
            self.profile_plot = gui.add_uplot(
                data=(PHASE, np.zeros_like(PHASE), np.full_like(PHASE, OFFSCREEN)),
                series=(
                    {"label": "phase %"},
                    {"label": "active profile Nm", "stroke": "#2ca02c", "width": 2},
                    {"label": "now", "stroke": "red", "width": 0, "points": {"show": True, "size": 12, "fill": "red"}},
                ),
                title="active profile against gait phase",
                scales={"x": {"time": False}, "y": {"auto": False, "range": [-16.0, 11.0]}},
                aspect=2.2,
            )
        with tabs.add_tab("Session"):
            self.session_md = gui.add_markdown("No session running.")
            self.pair_plot = gui.add_uplot(
                data=(PHASE, np.zeros_like(PHASE), np.zeros_like(PHASE)),
                series=(
                    {"label": "phase %"},
                    {"label": "A", "stroke": "#1f77b4", "width": 2},
                    {"label": "B", "stroke": "#9467bd", "width": 2},
                ),
                title="current pair",
                scales={"x": {"time": False}},
                aspect=2.2,
            )
            self.buttons: dict[str, viser.GuiButtonHandle] = {}
            if controls:
                self.buttons["tryA"] = gui.add_button("Try A again")
                self.buttons["tryB"] = gui.add_button("Try B again")
                self.buttons["A"] = gui.add_button("Prefer A", color="blue")
                self.buttons["B"] = gui.add_button("Prefer B", color="violet")
                self.buttons["none"] = gui.add_button("No preference", color="gray")
                for key, b in self.buttons.items():
                    b.on_click(self.panel._make_click(key))
            self.past_plot = gui.add_uplot(
                data=(PHASE, np.zeros_like(PHASE)),
                series=({"label": "phase %"}, {"label": "none yet", "stroke": "#dddddd", "width": 1}),
                title="all proposals so far",
                scales={"x": {"time": False}},
                legend={"show": False},
                aspect=2.2,
            )
        with tabs.add_tab("Profiles"):
            self.table_md = gui.add_markdown("")
        if controls:
            gui.add_divider()
            self.estop = gui.add_button("E-STOP", color="red")
            self.estop.on_click(self.panel._on_estop)
            self.reset = gui.add_button("Reset fault")
            self.reset.on_click(self.panel._on_reset)
        self._session_key: tuple | None = None
        self._past_n = -1
        self._table_key: str | None = None

    # --- refresh ------------------------------------------------------------------------
    def refresh(
        self, rows: np.ndarray, status: wire.Status | None, table: wire.Table | None, session: wire.SessionState | None, online: bool
    ) -> None:
        with self.server.atomic():
            self.banner.content = "" if online else "**Exo offline**: the daemon's liveliness is gone; reconnecting by itself ..."
            if len(rows):
                t = rows[:, COL["t"]]
                x = (t - t[-1]).astype(np.float32)
                for leg in ("l", "r"):
                    self.torque[leg].data = (
                        x,
                        rows[:, COL[f"tau_d_{leg}"]].astype(np.float32),
                        rows[:, COL[f"tau_hat_{leg}"]].astype(np.float32),
                        rows[:, COL[f"u_{leg}"]].astype(np.float32),
                    )
            if status is not None:
                self.status_md.content = _status_markdown(status, rows)
                if status.params is not None:
                    curve = torque_curves([status.params], PHASE)[0].astype(np.float32)
                    marker = np.full_like(PHASE, OFFSCREEN)
                    ph = rows[-1, COL["phase"]] if len(rows) else np.nan
                    if ph == ph:
                        i = int(round(float(ph) / 100.0 * (len(PHASE) - 1)))
                        marker[i] = curve[i]
                    self.profile_plot.data = _f32(PHASE, curve, marker)
            if table is not None:
                key = repr(table.rows)
                if key != self._table_key:
                    self._table_key = key
                    self.table_md.content = _table_markdown(table.rows)
            self._refresh_session(session)

    def _refresh_session(self, s: wire.SessionState | None) -> None:
        if s is None:
            return
        key = (s.session_id, s.iteration, s.phase, s.votes_stored)
        if key == self._session_key:
            return
        self._session_key = key
        self.session_md.content = _session_markdown(s)
        if s.option_a is not None and s.option_b is not None:
            a, b = torque_curves([s.option_a, s.option_b], PHASE).astype(np.float32)
            self.pair_plot.data = _f32(PHASE, a, b)
        voting = s.phase in ("vote", "trial_A", "trial_B") and s.option_a is not None
        for btn in self.buttons.values():
            btn.disabled = not voting
        if len(s.past) != self._past_n and s.past:
            self._past_n = len(s.past)
            past = s.past[-MAX_PAST:]
            curves = torque_curves(past, PHASE).astype(np.float32)
            n = len(curves)
            shades = [f"rgba(31, 119, 180, {0.15 + 0.85 * (i + 1) / n:.2f})" for i in range(n)]  # later = darker
            series: list[Any] = [{"label": "phase %"}, *[{"label": "", "stroke": c, "width": 1} for c in shades]]
            self.past_plot.series = tuple(series)
            self.past_plot.data = _f32(PHASE, *curves)


def _status_markdown(s: wire.Status, rows: np.ndarray) -> str:
    faults = "; ".join(s.faults) if s.faults else "none"
    temps = ""
    if len(rows):
        tl, tr = rows[-1, COL["temp_l"]], rows[-1, COL["temp_r"]]
        temps = f" | motors {tl:.0f} / {tr:.0f} degC" if tl == tl and tr == tr else ""
    speed = "-" if s.speed is None else f"{s.speed:.2f} m/s"
    cycle = "-"
    if len(rows) and rows[-1, COL["cycle_time"]] == rows[-1, COL["cycle_time"]]:
        cycle = f"{rows[-1, COL['cycle_time']]:.2f} s"
    lines = [
        f"**state** {s.state} | **profile** {s.mode}{' (' + s.label + ')' if s.label else ''}",
        f"**speed** {speed} | **cycle** {cycle} | **strides** {s.strides}{temps}",
        f"**faults** {faults}",
    ]
    if s.events:
        lines.append(f"_last event: {s.events[-1]}_")
    return "  \n".join(lines)


def _session_markdown(s: wire.SessionState) -> str:
    if s.phase == "done":
        va = "" if s.va is None else f" Validation accuracy {s.va:.2f}."
        return f"**Session {s.session_id} done** ({s.wearer}, {s.speed_mps:g} m/s).{va} {s.message}"
    what = {"trial_A": "walking with **A**", "trial_B": "walking with **B**", "vote": "**which felt better?**"}.get(s.phase, s.phase)
    return (
        f"**Session {s.session_id}** ({s.wearer}, {s.speed_mps:g} m/s): comparison {min(s.iteration + 1, s.total)} of {s.total}, "
        f"{s.votes_stored} votes stored. Now: {what}"
    )


def _table_markdown(rows: list[wire.TableRow]) -> str:
    head = "| speed m/s | a1 % | b1 Nm | a2 % | b2 Nm | a3 % | b3 Nm |\n|---|---|---|---|---|---|---|\n"
    return head + "\n".join(f"| {r.speed_mps:.2f} | " + " | ".join(f"{v:.1f}" for v in r.params) + " |" for r in rows)


class Panel:
    """Run with ``with Panel(settings) as p: p.serve_forever()`` (or call :meth:`start`)."""

    def __init__(self, settings: PanelSettings) -> None:
        self.s = settings
        self.keys = wire.keys(settings.device_id)
        rows = int(settings.window_s * 400) + 10  # telemetry is at most a few hundred samples/s
        self.data = PanelData(rows)
        self.session: zenoh.Session | None = None
        self._decl: list = []
        self.servers: list[viser.ViserServer] = []
        self.views: list[_View] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._click_lock = threading.Lock()
        self.updates = 0  # refreshes pushed to the browsers (for the benchmark)
        self.first_update_at: float | None = None  # time.monotonic() of the first
        self.refresh_s: deque[float] = deque(maxlen=2000)

    # --- lifetime -----------------------------------------------------------------------
    def start(self) -> Panel:
        self.session = open_zenoh("peer", list(self.s.listen), list(self.s.connect), False, 3000, self.s.zenoh_config)
        set_up_or_close(self._set_up, self.close)
        self._thread = threading.Thread(target=self._refresh_forever, name="panel-refresh", daemon=True)
        self._thread.start()
        return self

    def _set_up(self) -> None:
        """Subscriptions, then the viser servers (and their views)."""
        z = self.session
        assert z is not None  # opened by start()
        self._decl = [
            z.declare_subscriber(self.keys.telemetry, subscriber(self._on_telemetry, log, "telemetry")),
            z.declare_subscriber(self.keys.status, subscriber(self._on_latest("status", wire.Status), log, "status")),
            z.declare_subscriber(self.keys.table_state, subscriber(self._on_latest("table", wire.Table), log, "table")),
            z.declare_subscriber(self.keys.session_state, subscriber(self._on_latest("session", wire.SessionState), log, "session/state")),
            z.liveliness().declare_subscriber(self.keys.alive, self._on_alive, history=True),
        ]
        self.servers.append(self._server(self.s.port))
        self.views.append(_View(self, self.servers[0], controls=True))
        if self.s.observer_port is not None:
            self.servers.append(self._server(self.s.observer_port))
            self.views.append(_View(self, self.servers[1], controls=False))

    def _server(self, port: int) -> viser.ViserServer:
        server = viser.ViserServer(host=self.s.host, port=port, verbose=False)
        if port != 0 and server.get_port() != port:  # viser silently moves to the next port
            got = server.get_port()
            server.stop()
            raise PortBusy(f"port {port} is busy (viser would have used {got}); choose another with --port/--observer-port")
        return server

    @property
    def urls(self) -> list[str]:
        return [f"http://{self.s.host}:{srv.get_port()}" for srv in self.servers]

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        for srv in self.servers:
            srv.stop()
        close_session(self.session, self._decl)
        self.session = None

    def __enter__(self) -> Panel:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def serve_forever(self) -> None:
        # Wake now and then: a SIGTERM the kernel hands to one of viser's or zenoh's threads
        # runs its Python handler only once the main thread executes bytecode again.
        while not self._stop.wait(0.2):
            pass

    def stop(self) -> None:
        self._stop.set()

    # --- Zenoh inputs -------------------------------------------------------------------
    def _on_telemetry(self, payload: bytes | None) -> None:
        msg = wire.decode_as(payload, wire.Telemetry)  # a refusal is logged by the guard
        batch = batch_array(msg.columns, msg.rows)
        with self.data.lock:
            self.data.add_rows(batch)

    def _on_latest(self, field: str, cls: type[wire.Message]) -> Callable[[bytes | None], None]:
        """A subscriber handler keeping the latest valid ``cls`` message in ``self.data.<field>``."""

        def on_payload(payload: bytes | None) -> None:
            msg = wire.decode_as(payload, cls)
            with self.data.lock:
                setattr(self.data, field, msg)
                self.data.bump()

        return on_payload

    def _on_alive(self, sample: zenoh.Sample) -> None:
        with self.data.lock:
            self.data.exo_online = sample.kind == zenoh.SampleKind.PUT
            self.data.bump()

    # --- refresh ------------------------------------------------------------------------
    def _refresh_forever(self) -> None:
        """Push to the browsers when data arrives, at most ``update_hz`` times a second
        (woken by the Zenoh callbacks rather than polling, so a batch is not held back up to
        a polling period)."""
        period = 1.0 / self.s.update_hz
        seen = -1
        last_push = -math.inf
        while not self._stop.is_set():
            if not self.data.changed.wait(0.2):  # wake now and then to notice stop()
                continue
            early = last_push + period - time.monotonic()
            if early > 0 and self._stop.wait(early):
                break
            self.data.changed.clear()  # what arrives from here on is pushed next time
            with self.data.lock:
                version = self.data.version
                batches = list(self.data.batches)  # joined below, outside the lock the callbacks need
                status, table, session, online = self.data.status, self.data.table, self.data.session, self.data.exo_online
            if version == seen:
                continue
            seen = version
            last_push = time.monotonic()
            arr = join_batches(batches, self.data.window_rows)
            if len(arr):
                arr = thin_rows(arr[arr[:, COL["t"]] >= arr[-1, COL["t"]] - self.s.window_s], self.s.plot_points)
            c0 = time.process_time()
            for v in self.views:
                try:
                    v.refresh(arr, status, table, session, online)
                except Exception:
                    log.exception("panel refresh failed")
            self.refresh_s.append(time.process_time() - c0)
            self.updates += 1
            if self.first_update_at is None:
                self.first_update_at = last_push

    # --- actions (experimenter server only) ---------------------------------------------
    def _query(self, key: str, msg: wire.Message) -> wire.Message:
        assert self.session is not None
        for r in self.session.get(getattr(self.keys, key), payload=wire.encode(msg), timeout=5.0):
            if r.ok is None:
                raise RuntimeError(r.err.payload.to_bytes().decode(errors="replace") if r.err is not None else "no reply")
            return wire.decode(r.ok.payload.to_bytes())
        raise RuntimeError(f"no answer on {getattr(self.keys, key)}: is the PbBO service / daemon running?")

    def _make_click(self, what: str):
        def on_click(event: viser.GuiEvent) -> None:
            # Callbacks run on a thread pool and can overlap: one click at a time.
            with self._click_lock:
                notify = event.client.add_notification if event.client is not None else None
                with self.data.lock:
                    s = self.data.session
                try:
                    if s is None or s.option_a is None:
                        raise RuntimeError("no comparison is waiting")
                    if what.startswith("try"):
                        ack = self._query("session_control", wire.SessionControl(op="try", option=what[-1]))
                        ok, text = ack.ok, f"Option {what[-1]} again next"  # type: ignore[attr-defined]
                    else:
                        vote = wire.Vote(vote_id=uuid.uuid4().hex, session_id=s.session_id, iteration=s.iteration, choice=what)
                        ack = self._query("vote", vote)
                        ok = ack.ok  # type: ignore[attr-defined]
                        text = "Vote stored" if ok and ack.stored else ("Already stored" if ok else ack.error)  # type: ignore[attr-defined]
                except Exception as err:
                    ok, text = False, str(err)
                if notify is not None:
                    notify(
                        title="Vote" if not what.startswith("try") else "Try again",
                        body=text,
                        auto_close_seconds=3.0,
                        color=None if ok else "red",
                    )

        return on_click

    def _on_estop(self, event: viser.GuiEvent) -> None:
        try:
            reply = self._query("estop", wire.EStop(reason="panel e-stop button", source="panel"))
            text = "E-stop sent: torque to zero" if reply.ok else reply.error  # type: ignore[attr-defined]
        except Exception as err:
            text = f"E-STOP NOT CONFIRMED: {err}"
        if event.client is not None:
            event.client.add_notification(title="E-stop", body=text, auto_close_seconds=5.0, color="red")

    def _on_reset(self, event: viser.GuiEvent) -> None:
        try:
            reply = self._query("state", wire.StateRequest(op="reset"))
            text = "Fault reset: the exo is off until assistance is requested" if reply.ok else reply.error  # type: ignore[attr-defined]
        except Exception as err:
            text = str(err)
        if event.client is not None:
            event.client.add_notification(title="Reset", body=text, auto_close_seconds=4.0)

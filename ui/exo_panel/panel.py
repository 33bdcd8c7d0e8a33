"""The viser web panel: the exo in 3D, live plots, state you cannot miss, the day's actions.

Two web servers in one process, fed by the same Zenoh subscriptions:

* the **experimenter / wearer panel** (``--port``, default 8080): everything below plus every
  action: e-stop, assistance on/off and reset, the profile mode, the wearer, each speed's
  row (edit or delete), try again / vote / pause / resume of the session;
* the **observer view** (``--observer-port``, default 8081): the same 3D scene, plots,
  banners and numbers, but no button that votes, applies a profile or stops the exo: those
  controls do not exist on that server at all, so exposing its port cannot command the exo.

What it listens to (``exo_protocol.wire``): telemetry, status, the table, the session's state, a
study protocol's state, the heart rate, and the liveliness of the daemon (``alive``) and of
the session service (``laptop/alive``). What it is judged to mean, and which action can act
now, is :mod:`exo_panel.situation`; the HTML is :mod:`exo_panel.render`; the GUI of one server is
:mod:`exo_panel.view`, whose buttons call this panel as their :class:`exo_panel.view.Actions`;
the legs and exo in 3D are :mod:`exo_panel.scene`; the settings are :mod:`exo_panel.settings`.

Every command goes to its authority (the daemon or the session service) and its answer is
shown: a refusal with the authority's own reason, in the clicking browser's notification and
in the panel under the buttons. The GUI of a server is shared by every browser on it (one
wearer, many screens).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable

import numpy as np
import viser
import zenoh

from exo_panel.data import COL, PanelData, Presence, Snapshot, batch_array, join_batches, thin_rows
from exo_panel.settings import PanelSettings
from exo_panel.situation import Situation, judge
from exo_panel.stream import choose_stream
from exo_panel.view import View
from exo_protocol import wire
from exo_protocol.fleet import Fleet
from exo_protocol.zenoh_guard import subscriber
from exo_protocol.zenoh_session import NoAnswer, ask, close_session, open_zenoh, set_up_or_close

__all__ = ["COL", "Panel", "PanelData", "PanelSettings", "PortBusy", "Snapshot", "batch_array", "join_batches", "thin_rows"]

log = logging.getLogger("exo.panel")
TICK_S = 0.5  # s: ages, countdowns and staleness are redrawn this often even when nothing arrives
DAEMON_TIMEOUT_S = 3.0  # s for a command's answer from the daemon
SERVICE_TIMEOUT_S = 2.0  # s for the session service's (it answers from memory)


RESET_STATUS_S = 1.5  # s a reset waits for the daemon's next status, to show the state it left


class PortBusy(RuntimeError):
    pass


def reply_text(reply: wire.Message) -> str:
    """What a daemon's reply says beyond ok, in its words: a ``message`` in its detail, else each
    detail item but the request's echo (``op``), lists joined ('' when it says nothing more)."""
    detail = getattr(reply, "detail", None) or {}
    if isinstance(detail.get("message"), str) and detail["message"]:
        return str(detail["message"])
    parts = []
    for k, v in detail.items():
        if k == "op" or v in (None, "", [], {}):
            continue
        text = "; ".join(str(x) for x in v) if isinstance(v, (list, tuple)) else str(v)
        parts.append(f"{k.replace('_', ' ')}: {text}")
    return " · ".join(parts)


class Panel:
    """Run with ``with Panel(settings) as p: p.serve_forever()`` (or call :meth:`start`)."""

    def __init__(self, settings: PanelSettings) -> None:
        self.s = settings
        self.keys = wire.keys(settings.device_id)
        self.stream = choose_stream(settings.stream, settings.connect)  # full or remote
        rows = int(settings.window_s * 400) + 10  # telemetry is at most a few hundred samples/s
        self.data = PanelData(rows)
        self.fleet = Fleet()  # every exo this panel hears of (the Group tab)
        self.session: zenoh.Session | None = None
        self._decl: list = []  # the opened exo's subscriptions
        self._fleet_decl: list = []
        self._generation = 0  # bumps when another exo is opened: late samples of the last one are dropped
        self._device_lock = threading.RLock()  # a refresh never draws half of one exo and half of another
        self.servers: list[viser.ViserServer] = []
        self.views: list[View] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._click_lock = threading.RLock()  # a click's action may open another exo (which takes it too)
        self.updates = 0  # refreshes that pushed new telemetry to the browsers (for the benchmark)
        self.first_update_at: float | None = None  # time.monotonic() of the first
        self.refresh_s: deque[float] = deque(maxlen=2000)
        self.situation: Situation | None = None  # the latest verdict (tests and the benchmark read it)

    # --- lifetime -----------------------------------------------------------------------
    def start(self) -> Panel:
        self.session = open_zenoh("peer", list(self.s.listen), list(self.s.connect), False, 3000, self.s.zenoh_config)
        set_up_or_close(self._set_up, self.close)
        self._thread = threading.Thread(target=self._refresh_forever, name="panel-refresh", daemon=True)
        self._thread.start()
        return self

    def _set_up(self) -> None:
        """Subscriptions, then the viser servers (and their views)."""
        assert self.session is not None  # opened by start()
        self._fleet_decl = self.fleet.listen(self.session)
        self._decl = self._subscribe()
        self.servers.append(self._server(self.s.port))
        self.views.append(View(self.servers[0], self.s, actions=self))
        if self.s.observer_port is not None:
            self.servers.append(self._server(self.s.observer_port))
            self.views.append(View(self.servers[1], self.s, actions=None))

    def _server(self, port: int) -> viser.ViserServer:
        server = viser.ViserServer(host=self.s.host, port=port, verbose=False)
        if port != 0 and server.get_port() != port:  # viser silently moves to the next port
            got = server.get_port()
            server.stop()
            raise PortBusy(f"port {port} is busy (viser would have used {got}); choose another with --port/--observer-port")
        return server

    def _subscribe(self) -> list:
        """The opened exo's subscriptions (``self.keys``), each dropping what arrives for an exo
        opened before (a sample already on its way when the subscription is undeclared)."""
        z = self.session
        assert z is not None
        k, gen = self.keys, self._generation
        tel = k.telemetry if self.stream == "full" else k.remote_telemetry
        return [
            z.declare_subscriber(tel, subscriber(self._on_telemetry(gen), log, "telemetry")),
            z.declare_subscriber(k.status, subscriber(self._on_latest("status", wire.Status, gen), log, "status")),
            z.declare_subscriber(k.table_state, subscriber(self._on_latest("table", wire.Table, gen), log, "table")),
            z.declare_subscriber(k.session_state, subscriber(self._on_latest("session", wire.SessionState, gen), log, "session/state")),
            z.declare_subscriber(k.protocol_state, subscriber(self._on_latest("protocol", wire.ProtocolState, gen), log, "study/protocol")),
            z.declare_subscriber(k.heart_rate, subscriber(self._on_latest("heart", wire.HeartRate, gen), log, "hr")),
            z.liveliness().declare_subscriber(k.alive, self._on_presence("exo", gen), history=True),
            z.liveliness().declare_subscriber(k.laptop_alive, self._on_presence("service", gen), history=True),
        ]

    def open_exo(self, device_id: str) -> str:
        """Show (and, on the experimenter's server, command) exo ``device_id`` from now on: its
        subscriptions replace the last exo's, everything heard of that one is forgotten, and
        every view names the new one. ValueError when ``device_id`` cannot be an exo's id.
        What happened, in words."""
        if why := wire.device_id_problem(device_id):
            raise ValueError(f"exo id {device_id!r}: {why}")
        with self._click_lock, self._device_lock:  # the order a click takes them in
            was = self.s.device_id
            if device_id == was:
                return f"{device_id} is already open"
            if self.session is None:
                raise RuntimeError("the panel is closing")
            for d in self._decl:
                try:
                    d.undeclare()
                except Exception:  # noqa: BLE001 - a declaration the session already dropped
                    log.debug("undeclare failed", exc_info=True)
            self.s = dataclasses.replace(self.s, device_id=device_id)
            self.keys = wire.keys(device_id)
            with self.data.lock:  # a handler stores under this lock only if its generation is still the current one
                self._generation += 1
                self.data.forget()
            self._decl = self._subscribe()
            for v in self.views:
                v.opened(device_id)
        log.info("opened exo %s (was %s)", device_id, was)
        for srv in self.servers:  # every browser on either port hears of it, not only the one that clicked
            for client in srv.get_clients().values():
                client.add_notification(title=f"Now showing {device_id}", body=f"{was} is no longer shown here", auto_close_seconds=6.0)
        return f"Opened {device_id}: the panel shows it, and its e-stop and buttons act on it ({was} is no longer shown)"

    @property
    def urls(self) -> list[str]:
        return [f"http://{self.s.host}:{srv.get_port()}" for srv in self.servers]

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        for srv in self.servers:
            srv.stop()
        close_session(self.session, self._decl + self._fleet_decl)
        self.session = None

    def __enter__(self) -> Panel:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def serve_forever(self) -> None:
        # Wake now and then: a SIGTERM the kernel hands to one of viser's or zenoh's threads
        # runs its Python handler only once the main thread executes bytecode again.
        while not self._stop.wait(0.2):
            pass

    def stop(self) -> None:
        self._stop.set()

    # --- Zenoh inputs -------------------------------------------------------------------
    # Each handler belongs to the exo open when it was declared (``gen``): what it hears is kept
    # only while that exo is still the one open, checked under the data lock, so a sample
    # already on its way when another exo is opened never lands in the new one's view.
    def _on_telemetry(self, gen: int) -> Callable[[bytes | None], None]:
        def on_payload(payload: bytes | None) -> None:
            msg = wire.decode_as(payload, wire.Telemetry)  # a refusal is logged by the guard
            batch = batch_array(msg.columns, msg.rows)
            now = time.monotonic()
            with self.data.lock:
                if gen == self._generation:
                    self.data.add_rows(batch, now, msg.profile_positive)

        return on_payload

    def _on_latest(self, name: str, cls: type[wire.Message], gen: int) -> Callable[[bytes | None], None]:
        """A subscriber handler keeping the latest valid ``cls`` message as ``name`` (a status
        only when it names the exo open)."""

        def on_payload(payload: bytes | None) -> None:
            msg = wire.decode_as(payload, cls)
            now = time.monotonic()
            with self.data.lock:
                if gen != self._generation:
                    return
                if isinstance(msg, wire.Status) and msg.device_id != self.s.device_id:
                    log.warning("status naming %r on %s's key: ignored", msg.device_id[:40], self.s.device_id)
                    return
                self.data.keep(name, msg, now)

        return on_payload

    def _on_presence(self, name: str, gen: int) -> Callable[[zenoh.Sample], None]:
        """A liveliness handler: ``exo`` (the daemon) or ``service`` (the session service)."""

        def on_sample(sample: zenoh.Sample) -> None:
            present = sample.kind == zenoh.SampleKind.PUT
            with self.data.lock:
                if gen != self._generation:
                    return
                if getattr(self.data, name).present != present or getattr(self.data, name).since is None:
                    setattr(self.data, name, Presence(present, time.monotonic()))
                self.data.bump()

        return on_sample

    def latest_table(self) -> wire.Table | None:
        with self.data.lock:
            return self.data.table

    # --- refresh ------------------------------------------------------------------------
    def _refresh_forever(self) -> None:
        """Push to the browsers when data arrives, at most ``update_hz`` times a second, and
        every ``TICK_S`` regardless (ages, countdowns and staleness move on their own). Woken
        by the Zenoh callbacks rather than polling, so a batch is not held back up to a
        polling period."""
        period = 1.0 / self.s.update_hz
        seen, seen_tel = -1, -1
        last_push = last_tick = -math.inf
        arr = np.zeros((0, len(COL)))
        while not self._stop.is_set():
            self.data.changed.wait(TICK_S)  # wake now and then to notice stop() and to tick
            if self._stop.is_set():
                break
            early = last_push + period - time.monotonic()
            if early > 0 and self._stop.wait(early):
                break
            self.data.changed.clear()  # what arrives from here on is pushed next time
            with self._device_lock:
                seen, seen_tel, last_tick, last_push, arr = self._refresh_once(seen, seen_tel, last_tick, last_push, arr)

    def _refresh_once(
        self, seen: int, seen_tel: int, last_tick: float, last_push: float, arr: np.ndarray
    ) -> tuple[int, int, float, float, np.ndarray]:
        """One push to every view, if something changed or a tick is due; the loop's state after it."""
        with self.data.lock:
            version = self.data.version
            snap = self.data.snapshot(time.monotonic())
        if version == seen and snap.now - last_tick < TICK_S:
            return seen, seen_tel, last_tick, last_push, arr
        seen, last_tick = version, snap.now
        new_rows = snap.telemetry_version != seen_tel
        if new_rows:
            seen_tel = snap.telemetry_version
            last_push = snap.now
            arr = join_batches(list(snap.batches), self.data.window_rows)  # joined outside the lock
            if len(arr):
                arr = thin_rows(arr[arr[:, COL["t"]] >= arr[-1, COL["t"]] - self.s.window_s], self.s.plot_points)
        sit = judge(snap, self.s.device_id)
        self.situation = sit
        group = self.fleet.rows(snap.now)
        c0 = time.process_time()
        for v in self.views:
            try:
                v.refresh(snap, sit, arr, new_rows)
                v.refresh_fleet(group)
            except Exception:
                log.exception("panel refresh failed")
        if new_rows:
            self.refresh_s.append(time.process_time() - c0)
            self.updates += 1
            if self.first_update_at is None:
                self.first_update_at = last_push
        return seen, seen_tel, last_tick, last_push, arr

    # --- actions (experimenter server only) ---------------------------------------------
    def _ask(self, key: str, msg: wire.Message, timeout_s: float, device_id: str | None = None) -> wire.Message:
        """``msg`` to the queryable ``key`` (a name in ``wire.keys``) of ``device_id`` (default:
        the exo open); its decoded answer."""
        if self.session is None:
            raise RuntimeError("the panel is closing")
        keys = self.keys if device_id is None else wire.keys(device_id)
        try:
            raw = ask(self.session, getattr(keys, key), wire.encode(msg), timeout_s)
        except NoAnswer as err:
            who = "the session service" if key in ("vote", "session_control") else "the daemon"
            raise RuntimeError(f"{err}: is {who} running and reachable?") from None
        return wire.decode(raw)

    @staticmethod
    def _answer(reply: wire.Message) -> tuple[bool, str]:
        """(ok, the authority's reason when not) of any reply type."""
        ok = bool(getattr(reply, "ok", True))
        return ok, "" if ok else (getattr(reply, "error", "") or "refused without a reason")

    def _do(self, area: str, op: str, arg: str, view: View) -> tuple[str, bool, str]:
        """Carry out one action; (title, ok, what to tell the clinician)."""
        if area == "session":
            with self.data.lock:
                s = self.data.session
            if s is None:
                return "Session", False, "no session running"
            if op == "vote":
                vote = wire.Vote(vote_id=uuid.uuid4().hex, session_id=s.session_id, iteration=s.iteration, choice=arg)
                ack = self._ask("vote", vote, SERVICE_TIMEOUT_S)
                ok, why = self._answer(ack)
                if not ok:
                    return "Vote refused", False, why
                stored = bool(getattr(ack, "stored", False))
                choice = "no preference" if arg == "none" else f"prefer {arg}"
                return "Vote", True, f"Vote stored ({choice})" if stored else "Already stored"
            ctl = wire.SessionControl(op=op, option=arg)
            ok, why = self._answer(self._ask("session_control", ctl, SERVICE_TIMEOUT_S))
            done = {
                "try": f"Option {arg} is walked again next",
                "pause": "Paused: " + ("assisting with the table" if arg == "table" else "no torque"),
                "resume": "Resumed at the same pair",
            }[op]
            return ("Session" if ok else f"{op.capitalize()} refused"), ok, done if ok else why
        if area == "exo":
            if op == "state":
                if arg == "reset":
                    return self._reset()
                ok, why = self._answer(self._ask("state", wire.StateRequest(op=arg), DAEMON_TIMEOUT_S))
                done = {
                    "assist": "Assistance on",
                    "off": "Assistance off: no motor torque",
                }[arg]
                return ("Assistance" if ok else "Refused by the daemon"), ok, done if ok else why
            if op == "apply":
                ok, why = self._answer(self._ask("apply", wire.Apply(mode=arg, label=f"panel: {arg}"), DAEMON_TIMEOUT_S))
                return ("Profile" if ok else "Refused by the daemon"), ok, f"Profile now: {arg}" if ok else why
            if op == "wearer":
                who = view.picked_wearer()
                ok, why = self._answer(self._ask("wearer", wire.WearerSelect(wearer=who), DAEMON_TIMEOUT_S))
                if not ok:
                    return "Refused by the daemon", False, why
                self._fetch_table(None)
                return "Wearer", True, f"Selected: {who or 'the default table'}"
        if area == "fleet":
            want = view.picked_exo()
            if not want:
                return "Group", False, "choose the exo to open"
            return "Group", True, self.open_exo(want)
        if area == "table":
            t = self.latest_table()
            if t is None:
                return "Table", False, "no table from the daemon yet"
            if op == "delete":
                speed = view.picked_row_speed()
                if speed is None:
                    return "Table", False, "choose the row to delete"
                row = next((r.speed_mps for r in t.rows if f"{r.speed_mps:.2f}" == f"{speed:.2f}"), speed)
                msg = wire.TableSet(wearer=t.wearer, delete_speed_mps=row)
                done = f"Deleted the {speed:.2f} m/s row"
            else:
                speed, params = view.form_row()
                msg = wire.TableSet(wearer=t.wearer, speed_mps=speed, params=wire.Profile.of(params))
                done = f"Saved the {speed:.2f} m/s row"
            reply = self._ask("table", msg, DAEMON_TIMEOUT_S)
            ok, why = self._answer(reply)
            if not ok:
                return "Refused by the daemon", False, why
            if isinstance(reply, wire.Table):
                with self.data.lock:
                    self.data.keep("table", reply, time.monotonic())
            return "Table", True, f"{done} of {t.wearer or 'the default table'}"
        raise ValueError(f"unknown action {area}/{op}")

    def _reset(self) -> tuple[str, bool, str]:
        """Reset fault: the daemon's reply in its words (what it cleared, what stays and why), then
        the state its next status reports; never a success the daemon did not report."""
        reply = self._ask("state", wire.StateRequest(op="reset"), DAEMON_TIMEOUT_S)
        replied = time.monotonic()
        ok, why = self._answer(reply)
        if not ok:
            return "Reset refused", False, why
        said = reply_text(reply)
        # A status built just before the reset can arrive just after its reply: wait for one
        # that reports the state the reply names (or, failing that, take the latest heard).
        want = getattr(reply, "detail", {}).get("state")
        end = time.monotonic() + RESET_STATUS_S
        while True:  # the daemon publishes its status 5 times a second
            with self.data.lock:
                heard = self.data.latest.get("status")
            fresh = heard if heard is not None and heard.at > replied else None
            if fresh is not None and (want is None or getattr(fresh.msg, "state", None) == want):
                break
            if time.monotonic() > end:
                if fresh is not None:
                    break
                return "Reset", True, f"{said or 'the daemon accepted the reset'}; no status from it since to confirm the state"
            time.sleep(0.05)
        st = fresh.msg
        assert isinstance(st, wire.Status)
        if st.state == "fault":
            stays = "; ".join(st.faults) or "no reason given"
            return "Reset: still in FAULT", False, (f"{said}. " if said else "") + f"The daemon is still in fault: {stays}"
        now = "off: no torque until assistance is asked for" if st.state == "off" else st.state
        return "Reset", True, (f"{said}. " if said else "") + f"The daemon is now {now}"

    def _fetch_table(self, wearer: str | None) -> None:
        """Ask the daemon for a table now (after a wearer is selected) rather than wait for its next publication."""
        try:
            reply = self._ask("table", wire.TableGet(wearer=wearer), DAEMON_TIMEOUT_S)
        except (RuntimeError, wire.ProtocolError) as err:
            log.info("table not fetched: %s", err)
            return
        if isinstance(reply, wire.Table) and reply.ok:
            with self.data.lock:
                self.data.keep("table", reply, time.monotonic())

    def _view_of(self, event: viser.GuiEvent) -> View:
        for v in self.views:
            if v.controls:
                return v
        raise RuntimeError("no experimenter view")

    def click(self, area: str, op: str, arg: str) -> Callable[[viser.GuiEvent], None]:
        """A button's callback: carry out ``area``/``op`` (``arg``), show the outcome to the
        clicking browser and under the buttons."""

        def on_click(event: viser.GuiEvent) -> None:
            view = self._view_of(event)
            with self._click_lock:  # callbacks run on a thread pool and can overlap: one action at a time
                try:
                    title, ok, text = self._do(area, op, arg, view)
                except Exception as err:  # noqa: BLE001 - an answer for the clinician, whatever went wrong
                    title, ok, text = "Not done", False, str(err)
            view.show_result(area, ok, title, text)
            if event.client is not None:
                event.client.add_notification(title=title, body=text, auto_close_seconds=4.0 if ok else 8.0, color=None if ok else "red")

        return on_click

    def on_estop(self, event: viser.GuiEvent) -> None:
        """The e-stop: never disabled, never queued behind another action."""
        dev = self.s.device_id  # read once: the exo this e-stop goes to, named in its outcome
        try:
            reply = self._ask("estop", wire.EStop(reason="panel e-stop button", source="panel"), DAEMON_TIMEOUT_S, dev)
            ok, why = self._answer(reply)
            text = f"E-stop sent to {dev}: torque to zero" if ok else f"{dev}: {why}"
        except Exception as err:  # noqa: BLE001
            ok, text = False, f"E-STOP OF {dev} NOT CONFIRMED: {err}"
        self._view_of(event).show_result("estop", ok, "E-stop", text)
        if event.client is not None:
            event.client.add_notification(title="E-stop", body=text, auto_close_seconds=6.0, color="red")

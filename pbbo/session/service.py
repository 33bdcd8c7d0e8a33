"""The PbBO session service (laptop): drives a stored session against the daemon over Zenoh.

For each comparison it applies option A on the daemon, lets the wearer walk
``strides_per_trial`` strides (or until "next"), applies B, waits again, then waits for
the vote: from the panel (``session/vote`` queryable), from a prompt, or from a
simulated wearer that judges what it felt (the interaction torque of the trial's
strides). The vote is committed to SQLite before the next pair is proposed. After the
optimization votes come the blind validation pairs; then the recommendation is written
into the daemon's profile table at the session's speed and the daemon switches to it.

The laptop's liveliness token tells the daemon it is here; if the laptop vanishes
mid-trial the daemon falls back on its own (``network.on_laptop_lost``).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import zenoh

from pbbo.session.runner import Comparison, SessionRunner
from pbbo.wearers import PHASE_GRID, SimulatedWearer
from shared import wire
from shared.zenoh_session import close_session, make_config, set_up_or_close

log = logging.getLogger("exo.session")


class DaemonUnavailable(RuntimeError):
    """The daemon is not there, does not answer, or went away mid-session."""


class SessionStopped(Exception):
    """The service was closed while the session ran; every stored vote stays stored."""


@dataclass
class ServiceSettings:
    device_id: str = "exo1"
    connect: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    # Listening too (an ephemeral port) lets other peers, e.g. a panel in another process
    # that connects to the daemon, reach this service directly through zenoh's gossip.
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    mode: str = "peer"
    lease_ms: int = 3000
    zenoh_config: str | None = None
    strides_per_trial: int = 10
    settle_strides: int = 1  # strides after a switch that the wearer does not judge
    command_timeout_s: float = 5.0
    daemon_wait_s: float = 20.0
    stride_timeout_s: float = 120.0  # a trial longer than this (wall) is an error: is the wearer walking?


class FeltTorque:
    """Collects the interaction torque the wearer felt (left leg) against gait phase."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._rows: list[tuple[float, float]] = []
        self.recording = False
        self._warned = False

    def start(self) -> None:
        with self._lock:
            self._rows, self.recording = [], True

    def stop(self) -> np.ndarray:
        """The felt curve on :data:`pbbo.wearers.PHASE_GRID` (Nm), averaged per 1 % bin."""
        with self._lock:
            self.recording = False
            rows = np.array(self._rows) if self._rows else np.zeros((0, 2))
        curve = np.zeros(len(PHASE_GRID))
        if len(rows):
            bins = np.clip(np.round(rows[:, 0]).astype(int), 0, 100)
            sums = np.bincount(bins, weights=rows[:, 1], minlength=101)
            counts = np.bincount(bins, minlength=101)
            seen = counts > 0
            curve[seen] = sums[seen] / counts[seen]
            if (~seen).any() and seen.any():
                curve[~seen] = np.interp(PHASE_GRID[~seen], PHASE_GRID[seen], curve[seen], period=100.0)
        return curve

    def on_telemetry(self, msg: wire.Telemetry) -> None:
        if not self.recording:
            return
        cols = {c: i for i, c in enumerate(msg.columns)}
        try:
            ip, itrue, ihat = cols["phase"], cols["tau_true_l"], cols["tau_hat_l"]
        except KeyError as err:  # a daemon that sends other columns: nothing to record from it
            if not self._warned:
                log.warning("telemetry without column %s: the felt torque is not recorded", err)
                self._warned = True
            return
        with self._lock:
            for r in msg.rows:
                tau = r[itrue] if r[itrue] is not None else r[ihat]  # truth in simulation, else the NDOB estimate
                ph = r[ip]
                if ph is not None and tau is not None:
                    self._rows.append((ph, tau))


class SessionService:
    """One session against one daemon. Use as a context manager (closes Zenoh)."""

    def __init__(
        self,
        runner: SessionRunner,
        settings: ServiceSettings,
        wearer: SimulatedWearer | None = None,
        prompt: Callable[[Comparison], str] | None = None,
        on_progress: Callable[[wire.SessionState], None] | None = None,
    ) -> None:
        self.runner = runner
        self.s = settings
        self.sim_wearer = wearer
        self.prompt = prompt
        self.on_progress = on_progress
        self.keys = wire.keys(settings.device_id)
        self.status: wire.Status | None = None
        self._status_cv = threading.Condition()
        self._votes: queue.Queue[tuple[str, int, str]] = queue.Queue()
        self._controls: queue.Queue[wire.SessionControl] = queue.Queue()
        self.felt = FeltTorque()
        self.phase = "starting"
        self.message = ""
        self.session: zenoh.Session | None = None
        self._decl: list = []
        self._stop = threading.Event()
        self._daemon_alive = threading.Event()
        self.timings: list[float] = []  # vote stored -> next trial applied (s), for the benchmark
        self._vote_time: float | None = None

    # --- lifetime -----------------------------------------------------------------------
    def open(self) -> SessionService:
        conf = make_config(self.s.mode, self.s.listen, self.s.connect, False, self.s.lease_ms, self.s.zenoh_config)
        self.session = zenoh.open(conf)
        set_up_or_close(self._declare, self.close)
        return self

    def _declare(self) -> None:
        z = self.session
        assert z is not None  # opened by open()
        self._decl = [
            z.liveliness().declare_token(self.keys.laptop_alive),
            z.declare_subscriber(self.keys.status, self._on_status),
            z.declare_subscriber(self.keys.telemetry, self._on_telemetry),
            z.declare_queryable(self.keys.vote, self._on_vote),
            z.declare_queryable(self.keys.session_control, self._on_control),
            z.liveliness().declare_subscriber(self.keys.alive, self._on_daemon_alive, history=True),
        ]
        self._pub_state = z.declare_publisher(self.keys.session_state)
        self._pub_event = z.declare_publisher(self.keys.session_event)

    def close(self) -> None:
        self._stop.set()
        close_session(self.session, self._decl)
        self.session = None

    def __enter__(self) -> SessionService:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # --- inputs from Zenoh --------------------------------------------------------------
    def _on_status(self, sample: zenoh.Sample) -> None:
        try:
            msg = wire.decode(sample.payload.to_bytes(), wire.Status)
        except wire.ProtocolError as err:
            log.warning("bad status from daemon: %s", err)
            return
        with self._status_cv:
            self.status = msg  # type: ignore[assignment]
            self._status_cv.notify_all()

    def _on_telemetry(self, sample: zenoh.Sample) -> None:
        try:
            msg = wire.decode(sample.payload.to_bytes(), wire.Telemetry)
        except wire.ProtocolError:
            return
        self.felt.on_telemetry(msg)  # type: ignore[arg-type]

    def _on_daemon_alive(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._daemon_alive.set()
        else:
            self._daemon_alive.clear()
            log.warning("the daemon's liveliness is gone")

    def _on_vote(self, query: zenoh.Query) -> None:
        try:
            msg = wire.decode(query.payload.to_bytes() if query.payload is not None else None, wire.Vote)
            assert isinstance(msg, wire.Vote)
            if msg.session_id != self.runner.session_id:
                raise ValueError(f"vote refused: this is session {self.runner.session_id}, not {msg.session_id}")
            stored, dup = self.runner.record(msg.vote_id, msg.iteration, msg.choice)
            if stored:
                self._vote_time = time.monotonic()
                self._votes.put((msg.vote_id, msg.iteration, msg.choice))
                self.publish_event("vote", msg.iteration, choice=msg.choice)
            reply = wire.VoteAck(ok=True, stored=stored, duplicate=dup)
        except (wire.ProtocolError, ValueError) as err:
            reply = wire.VoteAck(ok=False, error=str(err))
        query.reply(query.key_expr, wire.encode(reply))

    def _on_control(self, query: zenoh.Query) -> None:
        try:
            msg = wire.decode(query.payload.to_bytes() if query.payload is not None else None, wire.SessionControl)
            self._controls.put(msg)  # type: ignore[arg-type]
            reply = wire.ok_reply()
        except wire.ProtocolError as err:
            reply = wire.error_reply(err)
        query.reply(query.key_expr, reply)

    # --- talking to the daemon ----------------------------------------------------------
    def command(self, key: str, msg: wire.Message) -> wire.Message:
        assert self.session is not None
        for r in self.session.get(getattr(self.keys, key), payload=wire.encode(msg), timeout=self.s.command_timeout_s):
            if r.ok is None:
                why = r.err.payload.to_bytes().decode(errors="replace") if r.err is not None else "no reply"
                raise DaemonUnavailable(f"{key}: {why}")
            reply = wire.decode(r.ok.payload.to_bytes())
            if isinstance(reply, wire.Reply) and not reply.ok:
                raise ValueError(f"daemon refused {key}: {reply.error}")
            return reply
        raise DaemonUnavailable(f"no answer from the daemon on {getattr(self.keys, key)} within {self.s.command_timeout_s:g} s")

    def wait_for_daemon(self) -> None:
        if not self._daemon_alive.wait(self.s.daemon_wait_s):
            raise DaemonUnavailable(
                f"no daemon '{self.s.device_id}' within {self.s.daemon_wait_s:g} s: is it running, is the endpoint right?"
            )
        deadline = time.monotonic() + self.s.daemon_wait_s
        with self._status_cv:
            while self.status is None:
                if not self._status_cv.wait(max(0.0, deadline - time.monotonic())):
                    raise DaemonUnavailable("the daemon publishes no status")

    def _strides(self) -> int:
        return self.status.strides if self.status else 0

    def wait_strides(self, n: int, interruptible: bool = True) -> str:
        """Wait until ``n`` more strides are done; returns 'done', 'next' or 'try:A'/'try:B'."""
        start = self._strides()
        deadline = time.monotonic() + self.s.stride_timeout_s
        while True:
            if interruptible:
                try:
                    c = self._controls.get_nowait()
                    return "next" if c.op == "next" else f"try:{c.option}"
                except queue.Empty:
                    pass
            if self._stop.is_set():
                raise SessionStopped()
            if self._strides() >= start + n:
                return "done"
            if time.monotonic() > deadline:
                raise DaemonUnavailable(f"no strides for {self.s.stride_timeout_s:g} s: is the wearer walking, the daemon assisting?")
            if not self._daemon_alive.is_set():
                raise DaemonUnavailable("the daemon went away during a trial")
            with self._status_cv:
                self._status_cv.wait(0.05)

    def apply(self, params: list[float], label: str) -> None:
        self.command("apply", wire.Apply(mode="trial", params=params, label=label))

    def publish_event(self, kind: str, iteration: int, **fields) -> None:
        """Publish a :class:`shared.wire.SessionEvent` (recorders write it); never fails the session."""
        r = self.runner
        try:
            msg = wire.SessionEvent(kind=kind, session_id=r.session_id, wearer=r.info["wearer"], speed_mps=float(r.info["speed_mps"]),
                                    iteration=iteration, validation=kind != "done" and iteration >= r.n_opt,
                                    t_wall=time.time(), **fields)  # fmt: skip
            if self.session is not None:
                self._pub_event.put(wire.encode(msg))
        except Exception:  # noqa: BLE001 - an event that cannot be sent is only logged
            log.exception("session event %s not published", kind)

    # --- the protocol -------------------------------------------------------------------
    def publish_state(self, cur: Comparison | None) -> wire.SessionState:
        r = self.runner
        blind = cur is not None and cur.kind == "val"
        state = wire.SessionState(
            session_id=r.session_id,
            wearer=r.info["wearer"],
            speed_mps=r.info["speed_mps"],
            phase=self.phase,
            iteration=cur.idx if cur else r.total,
            total=r.total,
            votes_stored=r.votes_stored,
            option_a=cur.a if cur else None,
            option_b=cur.b if cur else None,
            past=r.past_proposals(),
            validation=blind,
            va=r.va() if r.done else None,
            best=r.best() if r.votes_stored >= r.n_opt else None,
            message=self.message,
        )
        if self.session is not None:
            self._pub_state.put(wire.encode(state))
        if self.on_progress:
            self.on_progress(state)
        return state

    def _trial(self, cur: Comparison, option: str) -> np.ndarray:
        params = cur.a if option == "A" else cur.b
        self.apply(params, f"session {self.runner.session_id} comparison {cur.idx + 1}/{self.runner.total} option {option}")
        self.publish_event("applied", cur.idx, option=option, params=[float(v) for v in params])
        if self._vote_time is not None:
            self.timings.append(time.monotonic() - self._vote_time)
            self._vote_time = None
        self.phase = f"trial_{option}"
        self.publish_state(cur)
        self.wait_strides(self.s.settle_strides, interruptible=False)
        self.felt.start()
        outcome = self.wait_strides(self.s.strides_per_trial)
        curve = self.felt.stop()
        if outcome.startswith("try:"):
            self._controls.put(wire.SessionControl(op="try", option=outcome[-1]))
        return curve

    def _collect_vote(self, cur: Comparison, felt: dict[str, np.ndarray]) -> None:
        """Wait for this comparison's vote, serving 'try A/B again' meanwhile."""
        self.phase = "vote"
        self.publish_state(cur)
        if self.sim_wearer is not None:
            pref = self.sim_wearer.vote_curves(felt["A"], felt["B"])
            choice = {1: "A", -1: "B", 0: "none"}[pref]
            self.runner.record(uuid.uuid4().hex, cur.idx, choice)
            self.publish_event("vote", cur.idx, choice=choice)
            self._vote_time = time.monotonic()
            return
        if self.prompt is not None:
            while True:
                choice = self.prompt(cur)
                if choice in ("A", "B", "none"):
                    self.runner.record(uuid.uuid4().hex, cur.idx, choice)
                    self.publish_event("vote", cur.idx, choice=choice)
                    self._vote_time = time.monotonic()
                    return
                if choice in ("tryA", "tryB"):
                    felt[choice[-1]] = self._trial(cur, choice[-1])
                    self.phase = "vote"
                    self.publish_state(cur)
        while not self._stop.is_set():
            try:
                _, idx, _ = self._votes.get(timeout=0.1)
                if idx == cur.idx:
                    return
            except queue.Empty:
                pass
            try:
                c = self._controls.get_nowait()
                if c.op == "try":
                    felt[c.option] = self._trial(cur, c.option)
                    self.phase = "vote"
                    self.publish_state(cur)
            except queue.Empty:
                pass
            if self.runner.votes_stored > cur.idx:  # stored by the queryable already
                return
        raise SessionStopped()

    def run(self) -> dict:
        """Run (or resume) the session to its end; returns VA and the recommendation."""
        self.wait_for_daemon()
        self.command("state", wire.StateRequest(op="assist"))
        while (cur := self.runner.current()) is not None:
            felt = {"A": self._trial(cur, "A"), "B": self._trial(cur, "B")}
            while not self._controls.empty():  # "try A/B again" asked during a trial
                c = self._controls.get_nowait()
                if c.op == "try":
                    felt[c.option] = self._trial(cur, c.option)
            self._collect_vote(cur, felt)
        best = self.runner.best()
        speed = float(self.runner.info["speed_mps"])
        self.command("table", wire.TableSet(speed_mps=speed, params=best))
        self.command("apply", wire.Apply(mode="table", label="profile table"))
        self.phase = "done"
        self.message = f"optimized profile written to the table at {speed:g} m/s"
        self.publish_state(None)
        self.publish_event("done", self.runner.total, params=[float(v) for v in best], va=self.runner.va())
        return {"session_id": self.runner.session_id, "va": self.runner.va(), "best": best, "speed_mps": speed}

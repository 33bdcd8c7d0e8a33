"""The PbBO session service (laptop): drives a stored session against the daemon over Zenoh.

For each comparison it applies option A on the daemon, lets the wearer walk
``strides_per_trial`` strides (or until "next"), applies B, waits again, then waits for
the vote: from the panel (``session/vote`` queryable), from a prompt, or from a
simulated wearer that judges what it felt (the interaction torque of the trial's
strides). The vote is committed to SQLite before the next pair is proposed. After the
optimization votes come the blind validation pairs; then the recommendation is written
into the daemon's profile table at the session's speed and the daemon switches to it.

Strides count only as the daemon confirms them for the trial it applied
(:mod:`exo_pbbo.session.daemon_link`); a trial the daemon no longer applies (the laptop was
frozen past its lease, the daemon restarted) is applied again and walked from its start;
a vote is accepted only once the daemon confirmed both options walked. The laptop's
liveliness token tells the daemon it is here; if the laptop vanishes mid-trial the daemon
falls back on its own (``network.on_laptop_lost``).
"""

from __future__ import annotations

import logging
import os
import queue
import re
import socket
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import zenoh

from exo_pbbo.session.daemon_link import DaemonLink, DaemonUnavailable, TrialLost
from exo_pbbo.session.runner import Comparison, SessionRunner
from exo_pbbo.wearers import PHASE_GRID, SimulatedWearer
from exo_protocol import wire
from exo_protocol.profile import Profile
from exo_protocol.zenoh_guard import queryable, subscriber
from exo_protocol.zenoh_session import close_session, open_zenoh, set_up_or_close

log = logging.getLogger("exo.session")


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
    daemon_wait_s: float = 5.0  # s: no daemon by then is an error at once
    stride_timeout_s: float = 120.0  # a trial longer than this (wall) is an error: is the wearer walking?
    trial_retries: int = 3  # a trial lost this many times in a row ends the session with an error
    holder: str = ""  # who holds the exo's lease (default: this host and process)
    take_over: bool = False  # take the lease from a session whose laptop is known to be gone
    speed_margin_mps: float = 0.15  # m/s: the daemon's speed this far from the session's pauses it ...
    speed_strides: int = 3  # ... after this many strides in a row
    walking_budget_s: float = 900.0  # s of walking before a break (0: no breaks)
    break_s: float = 300.0  # s of rest
    break_assist: str = "table"  # what assists during a break or a pause: table or off
    break_resume: str = "manual"  # after a break: wait for "resume" (manual) or go on (auto)


class Paused(Exception):
    """A trial interrupted to pause the session; ``str()`` says why."""

    def __init__(self, why: str, assist: str, until: str) -> None:
        super().__init__(why)
        self.assist, self.until = assist, until  # until: "resume" (a control) or "speed" (back in range)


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
        """The felt curve on :data:`exo_pbbo.wearers.PHASE_GRID` (Nm), averaged per 1 % bin."""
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


_HOLDER_HERE = re.compile(r"(?:protocol on )?(?P<host>\S+) \(pid (?P<pid>\d+)\)")


def dead_local_holder(refusal: wire.Refused) -> int | None:
    """The pid of the lease's holder a ``lease_held`` ``refusal`` names (its detail) if it ran on
    this computer and is not running any more (a crashed or killed session here), else None:
    only then is taking over its lease known to be safe without asking the clinician."""
    holder = refusal.detail.get("holder") if refusal.code is wire.Code.LEASE_HELD else None
    m = _HOLDER_HERE.fullmatch(holder) if isinstance(holder, str) else None
    if m is None or m["host"] != socket.gethostname():
        return None
    pid = int(m["pid"])
    if pid == os.getpid():
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return pid
    except PermissionError:  # running, as another user
        return None
    return None


class SessionService:
    """One session against one daemon. Use as a context manager (closes Zenoh)."""

    def __init__(
        self,
        runner: SessionRunner | None,
        settings: ServiceSettings,
        wearer: SimulatedWearer | None = None,
        prompt: Callable[[Comparison], str] | None = None,
        on_progress: Callable[[wire.SessionState], None] | None = None,
    ) -> None:
        self._runner = runner  # None until :meth:`attach` (connect first, then create the session)
        self.s = settings
        self.sim_wearer = wearer
        self.prompt = prompt
        self.on_progress = on_progress
        self.keys = wire.keys(settings.device_id)
        self._votes: queue.Queue[tuple[str, int, str]] = queue.Queue()
        self._controls: queue.Queue[wire.SessionControl] = queue.Queue()
        self.felt = FeltTorque()
        self.phase = "starting"
        self.message = ""
        self.session: zenoh.Session | None = None
        self.link: DaemonLink | None = None
        self._decl: list = []
        self._stop = threading.Event()
        self._daemon_alive = threading.Event()
        self._walked: dict[int, set[str]] = {}  # comparison index -> options the daemon confirmed walked
        self._walking: tuple[str, int] = ("", 0)  # (option, strides confirmed) of the trial under way
        self._cur: Comparison | None = None  # the comparison under way
        self.walking_s = 0.0  # s walked since the last break
        self.break_remaining_s: float | None = None
        self._off_speed = 0  # strides in a row at a speed too far from the session's
        self._last_poll: float | None = None
        self.timings: list[float] = []  # vote stored -> next trial applied (s), for the benchmark
        self._vote_time: float | None = None

    # --- lifetime -----------------------------------------------------------------------
    def open(self) -> SessionService:
        self.session = open_zenoh(self.s.mode, self.s.listen, self.s.connect, False, self.s.lease_ms, self.s.zenoh_config)
        set_up_or_close(self._declare, self.close)
        return self

    def _declare(self) -> None:
        z = self.session
        assert z is not None  # opened by open()
        self.link = DaemonLink(z, self.keys, self.s.command_timeout_s)
        refuse_vote = lambda err: wire.error_reply(err, wire.VoteAck)  # noqa: E731
        self._decl = [
            z.liveliness().declare_token(self.keys.laptop_alive),
            z.declare_subscriber(self.keys.telemetry, subscriber(self._on_telemetry, log, "telemetry")),
            z.declare_queryable(self.keys.vote, queryable(self._on_vote, log, "session/vote", refuse_vote)),
            z.declare_queryable(self.keys.session_control, queryable(self._on_control, log, "session/control")),
            z.liveliness().declare_subscriber(self.keys.alive, self._on_daemon_alive, history=True),
        ]
        self._pub_state = z.declare_publisher(self.keys.session_state)
        self._pub_event = z.declare_publisher(self.keys.session_event)

    def close(self) -> None:
        """Let the exo's lease go, then close the Zenoh session (idempotent)."""
        self._stop.set()
        if self.session is not None:
            self.let_go()
        close_session(self.session, self._decl)
        self.session = None

    def stop(self) -> None:
        """End the session at the next wait (from a signal handler or another thread)."""
        self._stop.set()

    def __enter__(self) -> SessionService:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def walked(self, idx: int) -> set[str]:
        """Options of comparison ``idx`` the daemon confirmed walked."""
        return set(self._walked.get(idx, set()))

    @property
    def runner(self) -> SessionRunner:
        if self._runner is None:
            raise wire.Refused(wire.Code.NOT_READY, "no session yet: the service is still connecting to the daemon")
        return self._runner

    def attach(self, runner: SessionRunner) -> None:
        """The session this service runs (made once the daemon is there and the exo is held)."""
        self._runner = runner
        if self.link is not None and self.link.token:
            self.link.name_session(runner.session_id)

    # --- inputs from Zenoh --------------------------------------------------------------
    def _on_telemetry(self, payload: bytes | None) -> None:
        self.felt.on_telemetry(wire.decode_as(payload, wire.Telemetry))

    def _on_daemon_alive(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._daemon_alive.set()
        else:
            self._daemon_alive.clear()
            log.warning("the daemon's liveliness is gone")

    def _on_vote(self, payload: bytes | None) -> bytes:
        msg = wire.decode_as(payload, wire.Vote)
        if msg.session_id != self.runner.session_id:
            raise wire.Refused(wire.Code.STALE, f"vote refused: this is session {self.runner.session_id}, not {msg.session_id}")
        if not self.runner.store.has_vote(msg.vote_id):  # a repeated vote is acknowledged below, whatever was walked
            walked = self._walked.get(msg.iteration, set())
            if walked != {"A", "B"}:
                missing = " and ".join(o for o in ("A", "B") if o not in walked)
                why = f"vote refused: walk option {missing} first (the daemon has not confirmed it walked)"
                raise wire.Refused(wire.Code.NOT_READY, why)
        stored, dup = self.runner.record(msg.vote_id, msg.iteration, msg.choice)
        if stored:
            self._vote_time = time.monotonic()
            self._votes.put((msg.vote_id, msg.iteration, msg.choice))
            self.publish_event("vote", msg.iteration, choice=msg.choice)
        return wire.encode(wire.VoteAck(ok=True, stored=stored, duplicate=dup))

    def _on_control(self, payload: bytes | None) -> bytes:
        self._controls.put(wire.decode_as(payload, wire.SessionControl))
        return wire.ok_reply()

    # --- talking to the daemon ----------------------------------------------------------
    def _link(self) -> DaemonLink:
        if self.link is None:
            raise DaemonUnavailable("the service is not open")
        return self.link

    def command(self, key: str, msg: wire.Message) -> wire.Message:
        return self._link().command(key, msg)

    def wait_for_daemon(self) -> None:
        """The daemon's token within ``daemon_wait_s``, then bind to the one daemon that answers."""
        if not self._daemon_alive.wait(self.s.daemon_wait_s):
            raise DaemonUnavailable(
                f"no daemon '{self.s.device_id}' at {', '.join(self.s.connect)} within {self.s.daemon_wait_s:g} s:"
                " is it running, is the endpoint right?"
            )
        self._link().identify()

    def wait_strides(self, trial_id: str, n: int, interruptible: bool = True) -> str:
        """Wait until the daemon confirms ``n`` strides on ``trial_id``; returns 'done', 'next'
        or 'try:A'/'try:B'. :class:`TrialLost` if the daemon no longer applies it."""
        deadline = time.monotonic() + self.s.stride_timeout_s
        link = self._link()
        while True:
            c = self._next_control(interruptible)
            if c is not None:
                return "next" if c.op == "next" else f"try:{c.option}"
            if self._stop.is_set():
                raise SessionStopped()
            link.check_lease()
            try:
                walked = link.walked(trial_id)
            except DaemonUnavailable as err:  # unconfirmed strides are not counted: walk it again
                raise TrialLost(f"its progress could not be read: {err}") from None
            now = time.monotonic()
            if self._last_poll is not None:
                self.walking_s += min(now - self._last_poll, 1.0)
            self._last_poll = now
            if walked.strides != self._walking[1]:
                self._check_speed(walked.speed_mps)
                self._walking = (self._walking[0], walked.strides)
                if self._cur is not None and self.phase.startswith("trial_"):
                    self.publish_state(self._cur)
            if walked.strides >= n:
                return "done"
            if time.monotonic() > deadline:
                raise DaemonUnavailable(f"no strides for {self.s.stride_timeout_s:g} s: is the wearer walking, the daemon assisting?")
            if not self._daemon_alive.is_set():
                raise TrialLost("the daemon's presence went away")
            self._stop.wait(0.1)

    def _next_control(self, interruptible: bool) -> wire.SessionControl | None:
        """A try/next control if one waits (and ``interruptible``); a pause raises :class:`Paused`."""
        try:
            c = self._controls.get_nowait()
        except queue.Empty:
            return None
        if c.op == "pause":
            raise Paused("paused by the clinician", c.option or self.s.break_assist, "resume")
        if c.op == "resume":
            return None  # nothing is paused
        if not interruptible:
            self._controls.put(c)  # for the trial's counted strides
            return None
        return c

    def _check_speed(self, speed_mps: float | None) -> None:
        """:class:`Paused` once the daemon's speed has been too far from the session's for
        ``speed_strides`` strides in a row (the treadmill is not at the session's speed)."""
        target = float(self.runner.info["speed_mps"])
        if speed_mps is None or abs(speed_mps - target) <= self.s.speed_margin_mps:
            self._off_speed = 0
            return
        self._off_speed += 1
        if self._off_speed >= self.s.speed_strides:
            self._off_speed = 0
            raise Paused(
                f"the daemon measures {speed_mps:.2f} m/s but this session is at {target:.2f} m/s (more than"
                f" {self.s.speed_margin_mps:g} m/s off for {self.s.speed_strides} strides): set the treadmill to {target:.2f} m/s;"
                " the session goes on by itself once the speed is right",
                self.s.break_assist,
                "speed",
            )

    def _hold(self, why: str, assist: str, until: str, trial_id: str | None = None) -> None:
        """Pause: assistance ``table`` or ``off`` meanwhile, until a ``resume`` control or, for
        ``until == "speed"``, until the daemon's speed is back within the margin for 2 strides."""
        self.phase, self.message = "paused", why
        log.warning("session paused: %s", why)
        if until != "speed":  # the wearer keeps walking the trial while the treadmill is set right
            self.command("apply", wire.Apply(mode="table" if assist == "table" else "off", label="session paused"))
        self.publish_state(self._cur)
        good, last_strides = 0, -1
        target = float(self.runner.info["speed_mps"])
        while not self._stop.is_set():
            try:
                c = self._controls.get(timeout=0.1)
                if c.op == "resume":
                    break
                if c.op == "try":  # asked while paused: done once resumed
                    self._controls.put(c)
            except queue.Empty:
                pass
            self._link().check_lease()
            if until == "speed" and trial_id is not None:
                try:
                    w = self._link().walked(trial_id)
                except TrialLost:
                    break
                if w.strides != last_strides:
                    last_strides = w.strides
                    ok = w.speed_mps is not None and abs(w.speed_mps - target) <= self.s.speed_margin_mps
                    good = good + 1 if ok else 0
                    if good >= 2:
                        break
        else:
            raise SessionStopped()
        self.message = "resumed: the option is walked again from its start"
        self._last_poll = None

    def _break_if_due(self) -> None:
        """A rest once ``walking_budget_s`` of walking is done: assistance as ``break_assist``,
        a countdown of ``break_s``, then on at once (``auto``) or at ``resume`` (``manual``)."""
        if not self.s.walking_budget_s or self.walking_s < self.s.walking_budget_s:
            return
        self.command("apply", wire.Apply(mode="table" if self.s.break_assist == "table" else "off", label="break"))
        self.phase = "break"
        self.message = f"break: {self.walking_s / 60:.0f} min walked; rest {self.s.break_s / 60:.0f} min"
        log.warning(self.message)
        end = time.monotonic() + self.s.break_s
        while (left := end - time.monotonic()) > 0:
            if self._stop.is_set():
                raise SessionStopped()
            self.break_remaining_s = left
            self.publish_state(self._cur)
            self._link().check_lease()
            try:
                c = self._controls.get(timeout=min(1.0, left))
                if c.op == "resume":
                    break
            except queue.Empty:
                pass
        self.break_remaining_s = None
        self.walking_s = 0.0
        if self.s.break_resume == "manual":
            self._hold("break over: resume when the wearer is ready", self.s.break_assist, "resume")
        self._last_poll = None

    def publish_event(self, kind: str, iteration: int, **fields: object) -> None:
        """Publish a :class:`exo_protocol.wire.SessionEvent` (recorders write it); never fails the session.

        A validation pair's event says it is one, never which option is the optimized one."""
        r = self.runner
        try:
            msg = wire.SessionEvent(
                kind=kind,
                session_id=r.session_id,
                wearer=r.info["wearer"][:100],
                speed_mps=float(r.info["speed_mps"]),
                iteration=iteration,
                validation=kind != "done" and iteration >= r.n_opt,
                t_wall=time.time(),
                **fields,  # type: ignore[arg-type]
            )
            if self.session is not None:
                self._pub_event.put(wire.encode(msg))
        except Exception as err:  # noqa: BLE001 - an event that cannot be sent is only logged
            log.error("session event %s not published: %s", kind, err)

    # --- the protocol -------------------------------------------------------------------
    def publish_state(self, cur: Comparison | None) -> wire.SessionState:
        r = self.runner
        blind = cur is not None and cur.kind == "val"
        state = wire.SessionState(
            session_id=r.session_id,
            wearer=r.info["wearer"][:100],
            speed_mps=r.info["speed_mps"],
            phase=self.phase,
            iteration=cur.idx if cur else r.total,
            total=r.total,
            votes_stored=r.votes_stored,
            option_a=Profile.of(cur.a) if cur else None,
            option_b=Profile.of(cur.b) if cur else None,
            past=[Profile.of(x) for x in r.past_proposals()[-wire.MAX_PAST :]],
            validation=blind,
            va=r.va() if r.done else None,
            best=Profile.of(r.best()) if r.votes_stored >= r.n_opt else None,
            message=self.message[: wire.MAX_TEXT],
            walked=sorted(self._walked.get(cur.idx, set())) if cur else [],
            strides_walked=self._walking[1],
            strides_needed=self.s.settle_strides + self.s.strides_per_trial,
            walking_s=self.walking_s,
            walking_budget_s=self.s.walking_budget_s,
            break_remaining_s=self.break_remaining_s,
        )
        if self.session is not None:
            try:
                self._pub_state.put(wire.encode(state))
            except Exception as err:  # noqa: BLE001 - a closing session: the session itself goes on
                log.error("session state not published: %s", err)
        if self.on_progress:
            self.on_progress(state)
        return state

    def _trial(self, cur: Comparison, option: str) -> np.ndarray:
        """Walk ``option`` of ``cur`` until the daemon confirms its strides; the felt curve.
        A trial the daemon drops is applied again and walked from its start."""
        params = cur.a if option == "A" else cur.b
        self._cur = cur
        label = f"session {self.runner.session_id} comparison {cur.idx + 1}/{self.runner.total} option {option}"
        attempt = 0
        while attempt < self.s.trial_retries:
            self._break_if_due()
            try:
                trial_id = self._link().apply_trial(params, label)
            except DaemonUnavailable as err:
                self.message = f"option {option} could not be applied ({err}): trying again"
                log.warning(self.message)
                self._wait_for_daemon_back()
                attempt += 1
                continue
            self.publish_event("applied", cur.idx, option=option, params=Profile.of(params))
            if self._vote_time is not None:
                self.timings.append(time.monotonic() - self._vote_time)
                self._vote_time = None
            self.phase = f"trial_{option}"
            self._walking = (option, 0)
            self.message = "" if attempt == 0 else f"option {option} applied again: {self.message}"
            self.publish_state(cur)
            try:
                self.wait_strides(trial_id, self.s.settle_strides, interruptible=False)
                self.felt.start()
                outcome = self.wait_strides(trial_id, self.s.settle_strides + self.s.strides_per_trial)
            except TrialLost as err:
                self.felt.stop()
                self.message = f"the daemon dropped option {option} ({err}): walking it again from the start"
                log.warning(self.message)
                self._wait_for_daemon_back()
                attempt += 1
                continue
            except Paused as p:
                self.felt.stop()
                self._hold(str(p), p.assist, p.until, trial_id)
                continue  # the same option, walked again from its start
            curve = self.felt.stop()
            if self._walking[1] >= self.s.settle_strides + self.s.strides_per_trial:  # "next" or "try" may cut it short
                self._walked.setdefault(cur.idx, set()).add(option)
            if outcome.startswith("try:"):
                self._controls.put(wire.SessionControl(op="try", option=outcome[-1]))
            return curve
        raise DaemonUnavailable(f"the daemon dropped option {option} {self.s.trial_retries} times: see its status events")

    def hold_exo(self, wearer: str | None = None) -> None:
        """Take the exo's lease for this session (``wearer``'s; default the attached session's)
        and select its wearer, before any trial; ``ValueError`` naming the holder if another
        session has it. Called before the session is made, :meth:`attach` names it."""
        name = wearer if wearer is not None else self.runner.info["wearer"]
        sid = self._runner.session_id if self._runner is not None else 0
        holder = self.s.holder or f"{socket.gethostname()} (pid {os.getpid()})"
        try:
            self._link().acquire(holder, name, sid, self.s.take_over)
        except wire.Refused as refused:
            gone = dead_local_holder(refused)
            if gone is None:
                raise
            log.warning("the lease's holder, pid %d on this computer, is gone: taking its lease over", gone)
            self._link().acquire(holder, name, sid, take_over=True)
        self.command("wearer", wire.WearerSelect(wearer=name))

    def let_go(self) -> None:
        """Release the exo's lease (at the end, or when stopped)."""
        if self.link is not None:
            self.link.release()

    def _wait_for_daemon_back(self) -> None:
        deadline = time.monotonic() + max(self.s.daemon_wait_s, 10.0)
        while not self._daemon_alive.is_set():
            if self._stop.is_set():
                raise SessionStopped()
            if time.monotonic() > deadline:
                raise DaemonUnavailable("the daemon went away during a trial and did not come back")
            self._stop.wait(0.1)
        while True:  # a restarted daemon is another Zenoh session; a thawed laptop reconnects first
            try:
                self._link().identify()
                return
            except DaemonUnavailable:
                if time.monotonic() > deadline:
                    raise
                if self._stop.wait(0.5):
                    raise SessionStopped() from None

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
        if self._link().daemon_zid is None:
            self.wait_for_daemon()
        if not self._link().token:
            self.hold_exo()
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
        wearer = self.runner.info["wearer"]
        before = self.runner.store.accepted(wearer, speed)
        self.command("table", wire.TableSet(wearer=wearer, speed_mps=speed, params=Profile.of(best)))
        self.runner.store.accept(self.runner.session_id)
        self.command("apply", wire.Apply(mode="table", label="profile table"))
        self.phase = "done"
        self.message = f"optimized profile written to {wearer}'s table at {speed:g} m/s"
        if before is not None and before != self.runner.session_id:
            self.message += f" (replacing session {before}'s, still stored: `exo wearer accept {before}` puts it back)"
        self.publish_event("done", self.runner.total, params=Profile.of(best), va=self.runner.va())
        self.publish_state(None)
        return {"session_id": self.runner.session_id, "va": self.runner.va(), "best": best, "speed_mps": speed, "message": self.message}

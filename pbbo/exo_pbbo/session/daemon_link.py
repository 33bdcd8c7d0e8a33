"""The session service's link to one daemon: who it is, its commands, the progress of its trials.

Status and telemetry are publications any peer on the network can imitate, so nothing a
session decides rests on them. The link names the daemon it talks to, by the Zenoh id of
the session that answers its queries (``Reply.replier_id``, set by Zenoh, not by the
answering program): at :meth:`DaemonLink.identify` exactly one daemon must answer as the
device; a second is an error, never a coin toss. Every command is sent to all queryables
on the key, and only that daemon's answer is taken (others are logged and ignored).

Trial progress comes from the daemon's own answer about the trial it applied
(``cmd/trial`` with the id from the ``apply`` reply), checked for plausibility: more strides
than the time since the trial was applied allows (at ``min_cycle_s`` a stride) is refused
and logged, and a trial the daemon no longer applies (replaced, the laptop lost, a restart)
is reported so the service walks it again from its start.

A refusal is told by its code (:class:`exo_protocol.wire.Code`), never by its words: a command
carrying this link's token refused ``lease_lost`` means another session holds the exo now
(:class:`LeaseLost`); any other refusal is a :class:`exo_protocol.wire.Refused` with the
daemon's code, sentence and detail.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

import zenoh

from exo_protocol import wire
from exo_protocol.profile import Profile

log = logging.getLogger("exo.session")


class DaemonUnavailable(RuntimeError):
    """The daemon is not there, does not answer, or went away mid-session."""


class TrialLost(RuntimeError):
    """The daemon no longer applies the trial the session applied; ``str()`` says why,
    ``ended_by`` what ended it (:attr:`exo_protocol.wire.TrialProgress.ended_by`; "" unknown)."""

    def __init__(self, why: str, ended_by: str = "") -> None:
        super().__init__(why)
        self.ended_by = ended_by


@dataclass(frozen=True)
class Walked:
    """The daemon's confirmed progress on one trial."""

    trial_id: str
    strides: int
    elapsed_s: float
    speed_mps: float | None  # m/s, the daemon's estimate now


# Every queryable on the key is asked and every answer kept: the default consolidation keeps
# one answer per key expression, so a forger's could hide the daemon's.
ALL, NO_CONSOLIDATION = zenoh.QueryTarget.ALL, zenoh.ConsolidationMode.NONE
RETRY_S = 0.5  # s between renewals after one went unanswered


def _zid(reply: zenoh.Reply) -> str | None:
    rid = reply.replier_id
    return None if rid is None else str(rid.zid)


class LeaseLost(RuntimeError):
    """The session's lease on the exo is gone (expired while frozen, or taken over); ``str()`` says why."""


class DaemonLink:
    """Commands to, and trial progress from, the one daemon this session is bound to.

    While the link holds the exo's lease (:meth:`acquire`), every command that needs it
    carries its token, and a thread renews it at a third of its length.
    """

    def __init__(self, session: zenoh.Session, keys: wire.KeyExprs, timeout_s: float, min_cycle_s: float = 0.6) -> None:
        self.z, self.keys, self.timeout_s, self.min_cycle_s = session, keys, timeout_s, min_cycle_s
        self.daemon_zid: str | None = None
        self._best: dict[str, int] = {}  # trial id -> the most strides accepted so far
        self.token = ""
        self.lease_lost = ""  # why the lease was lost ('' while held, or never held)
        self._renewer: threading.Thread | None = None
        self._stop_renewing = threading.Event()
        self._holder: tuple[str, str, int] = ("", "", 0)
        # Every query names this Zenoh session as its source: the daemon binds the lease to it,
        # so the token is of no use from another session (exo_daemon.network.lease).
        self._source_id = session.declare_querier(keys.lease).id
        self._sn = 0
        self._sn_lock = threading.Lock()

    # --- the lease ---------------------------------------------------------------------
    def acquire(self, holder: str, wearer: str, session_id: int, take_over: bool = False) -> None:
        """Hold the exo for this session; ``wire.Refused`` (code ``lease_held``, the holder in its
        detail) if another session has it."""
        reply = self._take(holder, wearer, session_id, take_over)
        self.lease_lost = ""
        self._holder = (holder, wearer, session_id)
        lease_s = float(reply.detail.get("lease_s", 10.0))
        self._stop_renewing.clear()
        self._renewer = threading.Thread(target=self._renew_forever, args=(lease_s / 3.0,), name="lease-renew", daemon=True)
        self._renewer.start()

    def _take(self, holder: str, wearer: str, session_id: int, take_over: bool = False) -> wire.Reply:
        """Ask the daemon for the lease; its token is this link's from now on (``wire.Refused`` if refused)."""
        reply = self.command(
            "lease", wire.LeaseRequest(op="acquire", holder=holder, wearer=wearer, session_id=session_id, take_over=take_over)
        )
        assert isinstance(reply, wire.Reply)
        self.token = str(reply.detail.get("token", ""))
        return reply

    def _renew(self) -> None:
        holder, wearer, session_id = self._holder
        self.command("lease", wire.LeaseRequest(op="renew", holder=holder, wearer=wearer, session_id=session_id, token=self.token))

    def name_session(self, session_id: int) -> None:
        """The session this lease is for, once it exists (sent at the next renewal, and now)."""
        holder, wearer, _ = self._holder
        self._holder = (holder, wearer, session_id)
        self._renew()

    def _renew_forever(self, every_s: float) -> None:
        wait_s = every_s
        while not self._stop_renewing.wait(wait_s):
            try:
                self._renew()
                wait_s = every_s
            except (ValueError, LeaseLost) as err:  # expired (this laptop was frozen or cut off) or taken over
                try:  # the exo is this session's again if no other session took it meanwhile
                    self._take(*self._holder)
                except (ValueError, LeaseLost) as refused:
                    self.lease_lost = str(refused)
                    log.error("the session's lease on the exo is lost: %s (%s)", err, refused)
                    return
                except DaemonUnavailable:
                    wait_s = min(every_s, RETRY_S)
                    continue
                log.warning("the session's lease on the exo had lapsed (%s): no other session had taken it, so it is held again", err)
                wait_s = every_s
            except DaemonUnavailable as err:
                if self._stop_renewing.is_set():
                    return
                log.warning("lease not renewed this time: %s", err)
                wait_s = min(every_s, RETRY_S)  # soon again: the lease may be running out

    def release(self) -> None:
        """Let the exo go (a lost lease is not released: it is not ours any more)."""
        self._stop_renewing.set()
        if self._renewer is not None:
            self._renewer.join(timeout=self.timeout_s + 1.0)
        if self.token and not self.lease_lost:
            holder, wearer, sid = self._holder
            try:
                self.command("lease", wire.LeaseRequest(op="release", holder=holder, wearer=wearer, session_id=sid, token=self.token))
            except (ValueError, DaemonUnavailable) as err:
                log.warning("lease not released (it expires by itself): %s", err)
        self.token = ""

    def check_lease(self) -> None:
        """:class:`LeaseLost` if the lease this link held is gone."""
        if self.lease_lost:
            raise LeaseLost(self.lease_lost)

    def identify(self) -> str:
        """Bind to the daemon that answers on ``cmd/table``; :class:`DaemonUnavailable` if
        none does, or if more than one answers as this device."""
        zids = set()
        for r in self.z.get(
            self.keys.table, payload=wire.encode(wire.TableGet()), target=ALL, consolidation=NO_CONSOLIDATION, timeout=self.timeout_s
        ):
            if r.ok is not None and (zid := _zid(r)) is not None:
                zids.add(zid)
        if not zids:
            raise DaemonUnavailable(f"no daemon answers on {self.keys.table}")
        if len(zids) > 1:
            raise DaemonUnavailable(
                f"{len(zids)} Zenoh sessions answer as this exo ({', '.join(sorted(zids))}): refusing to guess which is the daemon;"
                " stop the other one, or give each exo its own device_id"
            )
        self.daemon_zid = zids.pop()
        log.info("bound to the daemon's Zenoh session %s", self.daemon_zid)
        return self.daemon_zid

    def command(self, key: str, msg: wire.Message) -> wire.Message:
        """The bound daemon's reply to ``msg`` on ``key``; ``wire.Refused`` with the daemon's code
        if it refused it, :class:`LeaseLost` if it refused this link's token for another session's."""
        if self.daemon_zid is None:
            self.identify()
        if self.token and isinstance(msg, (wire.Apply, wire.TableSet, wire.WearerSelect)):
            msg = dataclasses.replace(msg, lease=self.token)
        answer: wire.Message | None = None
        try:
            key_expr, payload = getattr(self.keys, key), wire.encode(msg)
            with self._sn_lock:
                self._sn += 1
                source = zenoh.SourceInfo(self._source_id, self._sn)
            t = self.timeout_s
            replies = list(self.z.get(key_expr, payload=payload, target=ALL, consolidation=NO_CONSOLIDATION, timeout=t, source_info=source))
        except zenoh.ZError as err:  # this laptop's Zenoh session is closed (shutting down)
            raise DaemonUnavailable(f"{key}: this laptop's Zenoh session cannot send: {err}") from None
        for r in replies:
            zid = _zid(r)
            if zid != self.daemon_zid:
                log.warning("an answer on %s from Zenoh session %s, not the daemon %s: ignored", key, zid, self.daemon_zid)
                continue
            if r.ok is None:
                why = r.err.payload.to_bytes().decode(errors="replace") if r.err is not None else "an error without a reason"
                raise DaemonUnavailable(f"{key}: {why[:300]}")
            try:
                answer = wire.decode(r.ok.payload.to_bytes())
            except wire.ProtocolError as err:
                raise DaemonUnavailable(f"{key}: the daemon's answer cannot be read: {err}") from None
        if answer is None:
            raise DaemonUnavailable(f"no answer from the daemon on {getattr(self.keys, key)} within {self.timeout_s:g} s")
        if isinstance(answer, (wire.Reply, wire.VoteAck, wire.Table)) and not answer.ok:
            code = answer.code or wire.Code.INTERNAL  # Reply.validate: a refusal has one
            # A command refused for this link's token: another session holds the exo. A renewal
            # refused so may be a lease that only lapsed: the renewer tries to take it again.
            if self.token and code is wire.Code.LEASE_LOST and not isinstance(msg, wire.LeaseRequest):
                self.lease_lost = answer.error
                raise LeaseLost(answer.error)
            detail = answer.detail if isinstance(answer, wire.Reply) else {}
            raise wire.Refused(code, f"daemon refused {key}: {answer.error}", **detail)
        return answer

    def apply_trial(self, params: Sequence[float], label: str) -> str:
        """Apply ``params`` (a profile, or the optimizer's vector of its six numbers) as a trial;
        returns the daemon's id for it."""
        reply = self.command("apply", wire.Apply(mode="trial", params=Profile.of(params), label=label))
        trial_id = reply.detail.get("trial_id") if isinstance(reply, wire.Reply) else None
        if not isinstance(trial_id, str) or not trial_id:
            raise DaemonUnavailable("the daemon applied the trial but gave no trial id: is it an older daemon?")
        self._best[trial_id] = 0
        return trial_id

    def walked(self, trial_id: str) -> Walked:
        """The daemon's word on ``trial_id``: :class:`TrialLost` if no longer applied."""
        p = self.command("trial", wire.TrialQuery(trial_id=trial_id))
        if not isinstance(p, wire.TrialProgress) or p.trial_id != trial_id:
            raise DaemonUnavailable(f"cmd/trial answered about another trial: {p}")
        if not p.applied:
            raise TrialLost(p.why or "the daemon no longer applies it", p.ended_by)
        best = self._best.get(trial_id, 0)
        possible = int(p.elapsed_s / self.min_cycle_s) + 1
        if p.strides > possible or p.strides < best:
            log.warning(
                "trial %s: %d strides in %.1f s is not plausible (at most %d; %d confirmed before): not counted",
                trial_id, p.strides, p.elapsed_s, possible, best,
            )  # fmt: skip
            return Walked(trial_id, best, p.elapsed_s, p.speed_mps)
        self._best[trial_id] = p.strides
        return Walked(trial_id, p.strides, p.elapsed_s, p.speed_mps)

    def exo_state(self, trial_id: str) -> str:
        """The exo's state now ("off", "assist", "fault"; "" if it could not be read), from the
        daemon's answer about ``trial_id`` (one it applied, ended or not)."""
        try:
            p = self.command("trial", wire.TrialQuery(trial_id=trial_id))
        except (DaemonUnavailable, wire.Refused):
            return ""
        return p.state if isinstance(p, wire.TrialProgress) else ""

    def is_alive(self, timeout_s: float) -> bool:
        return any(r.ok is not None for r in self.z.liveliness().get(self.keys.alive, timeout=timeout_s))

    def wait_until(self, deadline: float) -> None:
        time.sleep(max(0.0, min(0.1, deadline - time.monotonic())))

"""The daemon's commands over Zenoh, one handler each: payload in, reply bytes out.

Each handler decodes strictly (:mod:`exo_protocol.wire`: the profiles and rows in a message
are checked values already), applies the daemon's own rules once (:class:`ProfileLimits` for
a profile, :class:`ProfileTable` for a table, the lease, the supervisor's state) and either
applies it or raises :class:`exo_protocol.wire.Refused` with a code and a sentence saying why,
having changed nothing; :func:`exo_protocol.zenoh_guard.queryable` turns that into the refusal
the querier reads. The handlers a lease guards also get the Zenoh id the query says it comes
from (``source``, '' if none): a lease is bound to the session that took it
(:mod:`exo_daemon.network.lease`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

from exo_daemon.control.active_profile import ActiveProfile
from exo_daemon.control.loop import ControlLoop
from exo_daemon.control.profile_limits import ProfileLimits
from exo_daemon.control.profile_table import ProfileTable
from exo_daemon.control.table_file import ProfileTables, save_tables
from exo_daemon.network.lease import LeaseManager
from exo_daemon.network.trials import TrialTracker
from exo_daemon.settings import ExoConfig
from exo_protocol import wire


class Commands:
    """The handlers of ``cmd/apply``, ``cmd/table``, ``cmd/wearer``, ``cmd/lease``, ``cmd/state``,
    ``cmd/estop``, ``cmd/trial``.

    ``event(text)`` records a notable event (status events and the log); ``changed()`` asks
    for a status now; ``table_changed()`` for the table to be published. ``tables`` holds the
    default table and each wearer's; the active profile assists with :meth:`ProfileTables.active`.
    """

    def __init__(
        self,
        cfg: ExoConfig,
        loop: ControlLoop,
        profile: ActiveProfile,
        trials: TrialTracker,
        tables: ProfileTables,
        table_path: Path,
        event: Callable[[str], None],
        changed: Callable[[], None],
        table_changed: Callable[[], None],
    ) -> None:
        self.cfg, self.loop, self.profile, self.trials, self.table_path = cfg, loop, profile, trials, table_path
        self.event, self.changed, self.table_changed = event, changed, table_changed
        self.tables = tables
        self.limits = ProfileLimits(cfg.safe_bounds, cfg.actuator.peak_torque)
        self.lease = LeaseManager(cfg.network.session_lease_s, event)
        self.label = ""
        self._tables_lock = threading.Lock()

    def _refuse_in_fault(self) -> None:
        sup = self.loop.supervisor
        if sup.state.value == "fault":
            raise wire.Refused(wire.Code.IN_FAULT, f"in fault ({'; '.join(sup.faults)}): reset first")

    def _set_tables(self, tables: ProfileTables, why: str) -> None:
        """Save ``tables`` (checked already), then assist with their active table; a change the
        file could not be read back from is refused by the save (code ``full``) before anything
        is written or applied."""
        save_tables(tables, self.table_path)
        self.tables = tables
        self.profile.replace_table(tables.active())
        self.event(why)
        self.table_changed()

    def apply(self, payload: bytes | None, source: str = "") -> bytes:
        msg = wire.decode_as(payload, wire.Apply)
        if msg.mode != "off":  # turning assistance off is never refused
            self._refuse_in_fault()
            self.lease.check(msg.lease, f"apply {msg.mode}", source)
        trial_id = ""
        if msg.mode == "trial":
            assert msg.params is not None  # Apply.validate
            self.profile.set_trial(self.limits.admit(msg.params, "trial profile"))
            trial_id = self.trials.start()
        else:
            self.trials.end(f"mode {msg.mode} applied", "off" if msg.mode == "off" else "mode")
            {"table": self.profile.set_table, "transparent": self.profile.set_transparent, "off": self.profile.set_off}[msg.mode]()
        if msg.mode != "off":
            self.loop.supervisor.request_assist()
        self.label = msg.label
        self.changed()
        return wire.ok_reply(mode=msg.mode, trial_id=trial_id)

    def table(self, payload: bytes | None, source: str = "") -> bytes:
        msg = wire.decode(payload, (wire.TableGet, wire.TableSet))
        if isinstance(msg, wire.TableGet):
            wearer = self.tables.selected if msg.wearer is None else msg.wearer
            return self._table_reply(wearer)
        assert isinstance(msg, wire.TableSet)
        whose = msg.wearer or "the default"
        self.lease.check(msg.lease, f"a change of {whose} table", source)
        held = self.lease.current()
        if held is not None and held.wearer and wire.wearer_key(msg.wearer) != wire.wearer_key(held.wearer):
            raise wire.Refused(wire.Code.WRONG_WEARER, f"table_set refused: the session holding the exo is {held.wearer}'s, not {whose}'s")
        row = msg.row()  # the single-row form's speed is checked here, as its row is made
        with self._tables_lock:
            wearer = self.tables.name_of(msg.wearer)
            rows = self.tables.table_for(wearer).rows
            if msg.delete_speed_mps is not None:
                gone = msg.delete_speed_mps
                kept = [r for r in rows if abs(r.speed_mps - gone) > 1e-9]
                if len(kept) == len(rows):
                    raise wire.Refused(wire.Code.NOT_FOUND, f"no row at {gone:g} m/s in {wearer or 'the default'} table")
                if not kept and not wearer:
                    raise wire.Refused(
                        wire.Code.BAD_REQUEST,
                        "the default table keeps at least one row (it assists whoever has no table of their own): set another row first",
                    )
                new, what = ProfileTable(kept, self.limits), f"deleted the {gone:g} m/s row"
            elif msg.rows is not None:
                new = ProfileTable(msg.rows, self.limits)
                what = f"set {len(new)} rows"
            else:
                assert row is not None  # TableSet.validate: speed_mps and params
                new = ProfileTable([r for r in rows if r.speed_mps != row.speed_mps] + [row], self.limits)
                what = f"set the {row.speed_mps:g} m/s row"
            self._set_tables(self.tables.with_table(wearer, new), f"{wearer or 'default'} table: {what}, saved to {self.table_path.name}")
        return self._table_reply(wearer)

    def _table_reply(self, wearer: str) -> bytes:
        t = self.tables
        return wire.encode(wire.Table(rows=list(t.table_for(wearer).rows), wearer=t.name_of(wearer), wearers=sorted(t.wearers)))

    def table_message(self) -> wire.Table:
        """The selected wearer's table (what the panel shows)."""
        t = self.tables
        return wire.Table(rows=list(t.table_for(t.selected).rows), wearer=t.selected, wearers=sorted(t.wearers))

    def wearer(self, payload: bytes | None, source: str = "") -> bytes:
        msg = wire.decode_as(payload, wire.WearerSelect)
        self.lease.check(msg.lease, f"selecting {msg.wearer or 'no wearer'}", source)
        with self._tables_lock:
            name = self.tables.name_of(msg.wearer)
            if not self.tables.is_selected(name):
                own = self.tables.table_for(name)
                note = "" if not name or len(own) else " (no table of their own yet: the default table assists)"
                self._set_tables(self.tables.with_selected(name), f"wearer {name or '(none)'} selected{note}")
        self.changed()
        return wire.ok_reply(wearer=name)

    def lease_request(self, payload: bytes | None, source: str = "") -> bytes:
        msg = wire.decode_as(payload, wire.LeaseRequest)
        detail = self.lease.request(msg, source)
        self.changed()
        return wire.ok_reply(**detail)

    def state(self, payload: bytes | None) -> bytes:
        msg = wire.decode_as(payload, wire.StateRequest)
        sup = self.loop.supervisor
        if msg.op == "assist":
            if not sup.request_assist():
                raise wire.Refused(wire.Code.IN_FAULT, f"in fault ({'; '.join(sup.faults)}): reset first")
        elif msg.op == "off":
            sup.request_off()
            self.trials.end("assistance turned off", "off")  # a session pauses: its strides would not count
        else:
            return self._reset()
        self.changed()
        return wire.ok_reply(op=msg.op)

    def _reset(self) -> bytes:
        """A fault reset, answered with what it did: ``state`` after it, ``cleared`` (the
        faults it cleared) and ``stays`` (each fault that stays: kind, fault, why). A reset
        that leaves the exo in fault is refused (``in_fault``) with the same detail."""
        out = self.loop.supervisor.reset()
        detail = {"op": "reset", **out.detail()}
        self.changed()
        if out.stays:
            why = "; ".join(f"{f.describe()}: {reason}" for f, reason in out.stays)
            raise wire.Refused(wire.Code.IN_FAULT, f"still in fault: {why}", **detail)
        return wire.ok_reply(**detail)

    def estop(self, payload: bytes | None) -> bytes:
        msg = wire.decode_as(payload, wire.EStop)
        reason = f"e-stop: {msg.reason}" + (f" (from {msg.source})" if msg.source else "")
        self.loop.supervisor.estop(reason)
        self.event(reason)
        return wire.ok_reply(state="fault")

    def trial(self, payload: bytes | None) -> bytes:
        msg = wire.decode_as(payload, wire.TrialQuery)
        s = self.loop.last_sample
        return wire.encode(self.trials.progress(msg.trial_id, s.speed if s is not None else None))

    def laptop_lost(self, fallback: str) -> None:
        """The laptop's token went away: a trial falls back to ``fallback`` (table or off)."""
        if self.profile.mode != "trial":
            self.event("laptop disconnected")
            return
        self.profile.set_off() if fallback == "off" else self.profile.set_table()
        self.trials.end(f"the laptop was lost: fell back to {fallback}", "laptop_lost")
        self.label = ""
        self.event(f"laptop lost during a trial: fell back to {fallback}")

"""The daemon's commands over Zenoh, one handler each: payload in, reply bytes out.

Each handler decodes strictly (:mod:`shared.wire`), checks the request against the daemon's
own rules and either applies it or raises ``ValueError`` saying why, having changed nothing;
:func:`shared.zenoh_guard.queryable` turns that into the refusal the querier reads.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from daemon.control.active_profile import ActiveProfile
from daemon.control.loop import ControlLoop
from daemon.control.table_file import check_profile, save_table, table_from_rows, with_row
from daemon.network.trials import TrialTracker
from daemon.settings import ExoConfig
from shared import wire


def table_rows(profile: ActiveProfile) -> list[wire.TableRow]:
    return [wire.TableRow(speed_mps=r["speed_mps"], params=r["params"]) for r in profile.table.rows()]


class Commands:
    """The handlers of ``cmd/apply``, ``cmd/table``, ``cmd/state``, ``cmd/estop``, ``cmd/trial``.

    ``event(text)`` records a notable event (status events and the log); ``changed()`` asks
    for a status now; ``table_changed()`` for the table to be published.
    """

    def __init__(
        self,
        cfg: ExoConfig,
        loop: ControlLoop,
        profile: ActiveProfile,
        trials: TrialTracker,
        table_path: Path,
        event: Callable[[str], None],
        changed: Callable[[], None],
        table_changed: Callable[[], None],
    ) -> None:
        self.cfg, self.loop, self.profile, self.trials, self.table_path = cfg, loop, profile, trials, table_path
        self.event, self.changed, self.table_changed = event, changed, table_changed
        self.label = ""

    def _refuse_in_fault(self) -> None:
        sup = self.loop.supervisor
        if sup.state.value == "fault":
            raise ValueError(f"in fault ({'; '.join(sup.faults)}): reset first")

    def apply(self, payload: bytes | None) -> bytes:
        msg = wire.decode_as(payload, wire.Apply)
        if msg.mode != "off":
            self._refuse_in_fault()
        trial_id = ""
        if msg.mode == "trial":
            assert msg.params is not None  # Apply.validate
            check_profile(msg.params, self.cfg.safe_bounds, self.cfg.actuator.peak_torque)
            self.profile.set_trial(msg.params)  # knots checked again as the curve is made
            trial_id = self.trials.start()
        else:
            self.trials.end(f"mode {msg.mode} applied")
            self.profile.set_table() if msg.mode == "table" else self.profile.set_off()
        if msg.mode != "off":
            self.loop.supervisor.request_assist()
        self.label = msg.label
        self.changed()
        return wire.ok_reply(mode=msg.mode, trial_id=trial_id)

    def table(self, payload: bytes | None) -> bytes:
        msg = wire.decode(payload, (wire.TableGet, wire.TableSet))
        if isinstance(msg, wire.TableSet):
            peak = self.cfg.actuator.peak_torque
            if msg.rows is not None:
                new = table_from_rows(({"speed_mps": r.speed_mps, "params": r.params} for r in msg.rows), self.cfg.safe_bounds, peak)
            else:
                assert msg.speed_mps is not None and msg.params is not None  # TableSet.validate
                new = with_row(self.profile.table, msg.speed_mps, msg.params, peak)
            save_table(new, self.table_path)  # checked above: nothing is written or applied if refused
            self.profile.replace_table(new)
            self.event(f"profile table updated ({len(new)} speeds) and saved to {self.table_path.name}")
            self.table_changed()
        return wire.encode(wire.Table(rows=table_rows(self.profile)))

    def state(self, payload: bytes | None) -> bytes:
        msg = wire.decode_as(payload, wire.StateRequest)
        sup = self.loop.supervisor
        if msg.op == "assist":
            if not sup.request_assist():
                raise ValueError(f"in fault ({'; '.join(sup.faults)}): reset first")
        elif msg.op == "off":
            sup.request_off()
        else:
            sup.reset()
        self.changed()
        return wire.ok_reply(op=msg.op)

    def estop(self, payload: bytes | None) -> bytes:
        msg = wire.decode_as(payload, wire.EStop)
        reason = f"e-stop: {msg.reason}" + (f" (from {msg.source})" if msg.source else "")
        self.loop.supervisor.estop(reason)
        self.event(reason)
        return wire.ok_reply(state="fault")

    def trial(self, payload: bytes | None) -> bytes:
        msg = wire.decode_as(payload, wire.TrialQuery)
        return wire.encode(self.trials.progress(msg.trial_id))

    def laptop_lost(self, fallback: str) -> None:
        """The laptop's token went away: a trial falls back to ``fallback`` (table or off)."""
        if self.profile.mode != "trial":
            self.event("laptop disconnected")
            return
        self.profile.set_off() if fallback == "off" else self.profile.set_table()
        self.trials.end(f"the laptop was lost: fell back to {fallback}")
        self.label = ""
        self.event(f"laptop lost during a trial: fell back to {fallback}")

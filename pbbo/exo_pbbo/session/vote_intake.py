"""A comparison's vote, from where it comes: the panel (over Zenoh), a terminal prompt, or a
simulated wearer (:mod:`exo_pbbo.session.simulated_voter`), each a :class:`VoteSource`."""

from __future__ import annotations

import queue
import threading
import uuid
from collections.abc import Callable, Mapping
from typing import Protocol

import numpy as np

from exo_pbbo.session.controls import Controls
from exo_pbbo.session.interrupts import SessionStopped
from exo_pbbo.session.progress import Progress
from exo_pbbo.session.runner import Comparison, SessionRunner
from exo_pbbo.session.store import StoreUnwritable
from exo_protocol import wire

#: Walks an option ("A" or "B") of the comparison waiting for its vote again, as the wearer asked.
WalkAgain = Callable[[str], None]


class VoteSource(Protocol):
    """Where the votes of a session come from."""

    def collect(self, cur: Comparison, felt: Mapping[str, np.ndarray], walk_again: WalkAgain) -> None:
        """Return once the vote on ``cur`` is stored. ``felt``: the torque curves felt on "A" and
        "B" (Nm on :data:`exo_pbbo.wearers.PHASE_GRID`), renewed by ``walk_again``."""
        ...


class VoteIntake:
    """Stores a vote and says so: the session event, and the start of the wearer's wait."""

    def __init__(self, runner: Callable[[], SessionRunner], progress: Progress) -> None:
        self.runner, self.progress = runner, progress

    def record(self, vote_id: str, idx: int, choice: str) -> tuple[bool, bool]:
        """Store ``choice`` ("A", "B" or "none") on comparison ``idx``; ``(stored, duplicate)``
        as :meth:`exo_pbbo.session.runner.SessionRunner.record`, which refuses a wrong one."""
        stored, dup = self.runner().record(vote_id, idx, choice)
        if stored:
            self.progress.vote_stored()
            self.progress.publish_event("vote", idx, choice=choice)
        return stored, dup


class PanelVotes:
    """Votes from the panel: the ``session/vote`` queryable (:meth:`on_query`) stores them as they
    arrive, for the comparison under way once the daemon confirmed both its options walked;
    :meth:`collect` waits for the vote, walking an option again on the clinician's ``try``."""

    def __init__(
        self, intake: VoteIntake, runner: Callable[[], SessionRunner], progress: Progress, controls: Controls, stop: threading.Event
    ) -> None:
        self.intake, self.runner, self.progress, self.controls, self.stop = intake, runner, progress, controls, stop
        self._stored: queue.Queue[int] = queue.Queue()  # comparison indices of the votes stored

    def on_query(self, payload: bytes | None) -> bytes:
        """A :class:`exo_protocol.wire.Vote`; the :class:`exo_protocol.wire.VoteAck`, or ``ValueError`` saying why not."""
        msg = wire.decode_as(payload, wire.Vote)
        runner = self.runner()
        if msg.session_id != runner.session_id:
            raise wire.Refused(wire.Code.STALE, f"vote refused: this is session {runner.session_id}, not {msg.session_id}")
        if not runner.store.has_vote(msg.vote_id):  # a repeated vote is acknowledged below, whatever was walked
            walked = self.progress.walked(msg.iteration)
            if walked != {"A", "B"}:
                missing = " and ".join(o for o in ("A", "B") if o not in walked)
                why = f"vote refused: walk option {missing} first (the daemon has not confirmed it walked)"
                raise wire.Refused(wire.Code.NOT_READY, why)
        try:
            stored, dup = self.intake.record(msg.vote_id, msg.iteration, msg.choice)
        except StoreUnwritable as err:  # nothing stored: the same vote may be sent again once the disk has room
            raise wire.Refused(wire.Code.INTERNAL, f"the vote could not be stored: {err}") from None
        if stored:
            self._stored.put(msg.iteration)
        return wire.encode(wire.VoteAck(ok=True, stored=stored, duplicate=dup))

    def collect(self, cur: Comparison, felt: Mapping[str, np.ndarray], walk_again: WalkAgain) -> None:
        while not self.stop.is_set():
            try:
                if self._stored.get(timeout=0.1) == cur.idx:
                    return
            except queue.Empty:
                pass
            c = self.controls.take()
            if c is not None and c.op == "try":
                walk_again(c.option)
            if self.runner().votes_stored > cur.idx:  # stored by the queryable already
                return
        raise SessionStopped()


class PromptVotes:
    """Votes typed at a prompt: ``prompt(cur)`` answers "A", "B", "none", or "tryA"/"tryB" to walk an option again."""

    def __init__(self, prompt: Callable[[Comparison], str], intake: VoteIntake) -> None:
        self.prompt, self.intake = prompt, intake

    def collect(self, cur: Comparison, felt: Mapping[str, np.ndarray], walk_again: WalkAgain) -> None:
        while True:
            choice = self.prompt(cur)
            if choice in ("A", "B", "none"):
                self.intake.record(uuid.uuid4().hex, cur.idx, choice)
                return
            if choice in ("tryA", "tryB"):
                walk_again(choice[-1])

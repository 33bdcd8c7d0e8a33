"""``exo session resume`` and ``exo session pause``: the panel's Resume and Pause, from a shell.

Both send a :class:`exo_protocol.wire.SessionControl` to the running session's
``session/control`` (over Zenoh, like the panel), then listen to its ``session/state`` for up
to ``--wait`` seconds to say what it did. ``resume`` un-pauses a running session (``exo
session run --resume ID`` is what continues a stored one); it is refused while nothing is
paused, and after a fault it goes on only once the exo is out of fault (``exo assist reset``
first). A resume the session refuses exits 1 with its reason. Exit status: 0 done (or sent,
with nothing heard back), 1 refused, 3 no session answered.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time

import zenoh

from exo_pbbo.session.breaks import NOT_RESUMED
from exo_protocol import wire
from exo_protocol.zenoh_session import NoAnswer, ZenohUnavailable, ask, close_session, open_zenoh


class _States:
    """The session states heard since :meth:`mark` (the subscriber's thread appends)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._seen: list[wire.SessionState] = []

    def on_sample(self, sample: zenoh.Sample) -> None:
        try:
            st = wire.decode_as(sample.payload.to_bytes(), wire.SessionState)
        except wire.ProtocolError:
            return  # not a session state this side can read: not the session's word
        with self._lock:
            self._seen.append(st)

    def since(self, n: int) -> list[wire.SessionState]:
        with self._lock:
            return self._seen[n:]

    def mark(self) -> int:
        with self._lock:
            return len(self._seen)


def outcome(op: str, heard: list[wire.SessionState]) -> tuple[int, str] | None:
    """(exit status, line to print) once ``heard`` (states after the control was sent) tells
    what ``op`` did; None while it does not tell yet."""
    for st in heard:
        if op == "resume" and st.phase == "paused" and st.message.startswith(NOT_RESUMED):
            return 1, f"not resumed, the exo is in fault: {st.message.removeprefix(NOT_RESUMED + ': ')}"
        if op == "resume" and st.phase.startswith("trial_"):
            return 0, f"resumed: walking option {st.phase.removeprefix('trial_')}"
        if op == "pause" and st.phase == "paused":
            return 0, f"paused: {st.message}" if st.message else "paused"
        if st.phase in ("done", "stopped"):
            return 0, f"the session ended: {st.message}" if st.message else "the session ended"
    return None


def run(args: argparse.Namespace) -> int:
    """Send ``args.cmd`` (resume or pause) to the session on ``args.device_id``; print what it did."""
    keys = wire.keys(args.device_id)
    msg = wire.SessionControl(op=args.cmd, option=args.assist if args.cmd == "pause" else "")
    where = ", ".join(args.connect or ["tcp/127.0.0.1:7447"])
    try:
        z = open_zenoh("client", [], args.connect or ["tcp/127.0.0.1:7447"], False, 3000, args.zenoh_config)
    except ZenohUnavailable as err:
        print(f"error: {err}", file=sys.stderr)
        return 3
    states = _States()
    sub = z.declare_subscriber(keys.session_state, states.on_sample)
    try:
        n = states.mark()
        try:
            reply = wire.decode_as(ask(z, keys.session_control, wire.encode(msg)), wire.Reply)
        except NoAnswer:
            print(f"error: no session running on '{args.device_id}' answered at {where}", file=sys.stderr)
            return 3
        except wire.ProtocolError as err:
            print(f"error: the session answered something this side cannot read: {err}", file=sys.stderr)
            return 3
        if not reply.ok:
            print(f"refused: {reply.error}", file=sys.stderr)
            return 1
        deadline = time.monotonic() + args.wait
        while (said := outcome(args.cmd, states.since(n))) is None and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        close_session(z, [sub])
    if said is None:
        print(f"{args.cmd} sent; the session said nothing of it within {args.wait:g} s")
        return 0
    code, line = said
    print(line, file=sys.stderr if code else sys.stdout)
    return code

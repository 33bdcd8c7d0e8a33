"""Zenoh callbacks that turn any input into an answer or a logged refusal, never a traceback.

Every queryable and subscriber of the daemon, the session service and the panel is wrapped
here, so the whole class of failure stays fixed rather than each handler catching what it
thought of:

* :func:`queryable`: the handler gets the payload and returns the reply's bytes; a
  :class:`ValueError` becomes a refusal saying why, with its code (an
  :class:`exo_protocol.wire.Refused`'s own, ``bad_request`` for any other, a
  :class:`exo_protocol.wire.ProtocolError` among them), anything else a refusal with code
  ``internal`` saying it was an internal error (logged in one line, with the error's type, no
  traceback). The query is always answered.
* :func:`subscriber`: the handler gets the payload; whatever it raises is logged in one
  line and the sample is dropped.

Logging is rate-limited per callback (one line per ``LOG_EVERY_S``, with the count of the
refusals in between), so a flood of hostile messages cannot fill a disk or a journal.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import zenoh

from exo_protocol import wire

LOG_EVERY_S = 5.0


class _RateLimitedLog:
    def __init__(self, log: logging.Logger, what: str) -> None:
        self.log, self.what = log, what
        self._lock = threading.Lock()
        self._last = -float("inf")
        self._quiet = 0

    def __call__(self, level: int, text: str) -> None:
        now = time.monotonic()
        with self._lock:
            if now - self._last < LOG_EVERY_S:
                self._quiet += 1
                return
            quiet, self._quiet, self._last = self._quiet, 0, now
        more = f" ({quiet} more since the last line)" if quiet else ""
        self.log.log(level, "%s: %s%s", self.what, text[:500], more)


def _payload(x: zenoh.Query | zenoh.Sample) -> bytes | None:
    p = x.payload
    return None if p is None else p.to_bytes()


def source_zid(query: zenoh.Query) -> str:
    """The Zenoh id of the session a query says it comes from (its source info), '' if it says none.

    The querier sets it: in peer mode it is a claim, not a proof (see the README's security section)."""
    info = query.source_info
    return "" if info is None else str(info.source_id.zid)


def queryable(
    handler: Callable[..., bytes],
    log: logging.Logger,
    what: str,
    refuse: Callable[[BaseException], bytes] = wire.error_reply,
    with_source: bool = False,
) -> Callable[[zenoh.Query], None]:
    """A queryable callback: every query gets ``handler``'s reply or ``refuse(err)``, the
    refusal ``err`` stands for (:func:`exo_protocol.wire.refusal`). ``handler(payload)``, or
    ``handler(payload, source)`` with ``with_source`` (``source``: :func:`source_zid`)."""
    note = _RateLimitedLog(log, what)

    def on_query(query: zenoh.Query) -> None:
        try:
            reply = handler(_payload(query), source_zid(query)) if with_source else handler(_payload(query))
        except ValueError as err:  # refused on its merits: malformed, out of bounds, wrong state
            note(logging.INFO, f"refused: {err}")
            reply = refuse(err)
        except Exception as err:  # noqa: BLE001 - an answer, whatever went wrong
            note(logging.ERROR, f"internal error: {type(err).__name__}: {err}")
            reply = refuse(err)
        try:
            query.reply(query.key_expr, reply, express=True)  # at the query's priority (zenoh >= 1.1)
        except Exception as err:  # noqa: BLE001 - the querier is gone: nothing to answer
            note(logging.INFO, f"reply not sent: {err}")
        finally:
            # Finalized now, not when the object is collected: a traceback a handler keeps
            # would otherwise hold it, and the querier would wait for its timeout.
            query.drop()

    return on_query


def subscriber(handler: Callable[[bytes | None], None], log: logging.Logger, what: str) -> Callable[[zenoh.Sample], None]:
    """A subscriber callback: a sample ``handler`` refuses is logged (rate-limited) and dropped."""
    note = _RateLimitedLog(log, what)

    def on_sample(sample: zenoh.Sample) -> None:
        try:
            handler(_payload(sample))
        except ValueError as err:
            note(logging.WARNING, f"dropped: {err}")
        except Exception as err:  # noqa: BLE001 - a bad sample must not kill a zenoh thread
            note(logging.ERROR, f"dropped after an internal error: {type(err).__name__}: {err}")

    return on_sample

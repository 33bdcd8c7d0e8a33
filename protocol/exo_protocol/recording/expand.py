"""A recording rewritten as Foxglove reads it best: one message per sample, Foxglove's channels.

The daemon's own recorder writes the wire messages as published (``/wire/<type>``: one
message per 33 ms telemetry batch), which Foxglove can only show as batches. :func:`expand`
reads such a file (whole or cut off) as every reader does, each batch expanded into its
samples with their own times, and writes those records into a new file with the laptop
recorder's channels, ``/log``, ``/tf`` and ``/scene`` included. A file already written per
sample comes out with the same records. The source's metadata and health records are kept;
the new file adds no health record of its own.
"""

from __future__ import annotations

from pathlib import Path

from exo_protocol.recording.reader import ReadState, info, iter_records
from exo_protocol.recording.recorder import Recorder


def expand(src: str | Path, out: str | Path) -> tuple[ReadState, int]:
    """Write ``src``'s records, expanded, into ``out``; returns how ``src`` was read and the messages written."""
    src, out = Path(src), Path(out)
    meta = info(src).metadata.get("recording", {})
    newest = [float(meta.get("wall_s", 0.0))]
    rec = Recorder(out, threaded=False, fsync=False, wall_clock=lambda: newest[0], health=False,
                   metadata=meta | {"expanded_from": src.name})  # fmt: skip
    st = ReadState(src)
    with rec:
        for topic, ns, record in iter_records(src, None, st):
            newest[0] = max(newest[0], ns / 1e9)
            rec.write(topic, record)
    return st, rec.messages

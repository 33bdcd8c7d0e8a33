"""Recordings in MCAP: every stream of a walk, one channel each, readable after a crash.

- :mod:`~exo_protocol.recording.channels`: the channels, their JSON schemas, wire message -> records
- :mod:`~exo_protocol.recording.recorder`: :class:`Recorder` (queue + writer thread, 1 s chunks, fsync)
- :mod:`~exo_protocol.recording.zenoh_recorder`: the laptop-side recorder over Zenoh
- :mod:`~exo_protocol.recording.marks`: condition marks for a study protocol
- :mod:`~exo_protocol.recording.reader`: reading whole or cut-off files; ``info``
- :mod:`~exo_protocol.recording.export`: CSV / Parquet tables

Nothing here imports ``pbbo`` or ``ui`` (the daemon records with it on the exo).
"""

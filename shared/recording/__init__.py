"""Recordings in MCAP: every stream of a walk, one channel each, readable after a crash.

- :mod:`~shared.recording.channels`: the channels, their JSON schemas, wire message -> records
- :mod:`~shared.recording.recorder`: :class:`Recorder` (queue + writer thread, 1 s chunks, fsync)
- :mod:`~shared.recording.zenoh_recorder`: the laptop-side recorder over Zenoh
- :mod:`~shared.recording.marks`: condition marks for a study protocol
- :mod:`~shared.recording.reader`: reading whole or cut-off files; ``info``
- :mod:`~shared.recording.export`: CSV / Parquet tables

Nothing here imports ``pbbo`` or ``ui`` (the daemon records with it on the exo).
"""

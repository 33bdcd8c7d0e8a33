"""What Foxglove sees in an MCAP file, read with the ``mcap`` package alone (any version of the project's files).

Usage: python docs/measurements/2026-12-23-recordings-probe.py FILE.mcap
Prints the span of log times, the channels with no messages, the schemas, and for the left
leg's telemetry how many distinct log times its samples have and whether they only increase.
"""

import sys

from mcap.reader import make_reader

with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None
    stats = summary.statistics
    counts = stats.channel_message_counts
    print(f"file: {sys.argv[1]}")
    print(f"span of log times: {(stats.message_end_time - stats.message_start_time) / 1e9:.1f} s")
    empty = sorted(c.topic for cid, c in summary.channels.items() if counts.get(cid, 0) == 0)
    print(f"channels: {len(summary.channels)}, empty: {len(empty)} {empty}")
    print("schemas:", ", ".join(sorted({s.name for s in summary.schemas.values()})))
    times = [m.log_time for _, _, m in reader.iter_messages(topics=["/exo/telemetry/left"], log_time_order=False)]
    rising = all(b > a for a, b in zip(times, times[1:]))
    print(f"/exo/telemetry/left: {len(times)} samples, {len(set(times))} distinct log times, strictly increasing: {rising}")

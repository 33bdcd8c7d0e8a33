"""Replay the shipped stopping rule, and the constants it had before the sampler changed, on the
held-out sessions an `exo bench pbbo --part wearers --sets held-out` run recorded.

Usage: .venv/bin/python docs/measurements/2026-12-23-pbbo-stopping-replay.py BENCH_JSON

The rule never changes a proposal, so replaying it on recorded sessions gives what a run with
those constants would print; for information only (the constants were chosen on the tuning
wearers, `docs/measurements/2026-12-23-pbbo-stopping-tune.py`).
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace

from exo_bench.pbbo_stopping import print_stopping
from exo_pbbo.settings import StoppingSettings, load_pbbo_config

with open(sys.argv[1]) as f:
    sessions = json.load(f)["sets"]["held-out"]["PbBO"]["per_session"]
protocol = load_pbbo_config().protocol
for s in (protocol.stopping, StoppingSettings(jnd_nm=0.4, settled_votes=5, p_beats=0.7, min_votes=6, typical_votes=17)):
    print_stopping("held-out", sessions, s, replace(protocol, stopping=s))

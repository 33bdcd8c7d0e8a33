"""Recording benchmark: ``exo bench recording`` prints deadline misses with and without recording.

The daemon runs in real time (1 kHz) on the simulated exo with its Zenoh node, as deployed,
for ``--seconds`` per run, in three arms run in turn (``--rounds`` times, the order rotated
each round so that drift of the machine falls on every arm alike):

* ``none``: no recorder;
* ``laptop``: ``exo recording run`` in a process of its own (the laptop-side recorder,
  subscribing over Zenoh on loopback), on the laptop's share of the cores;
* ``exo``: the on-exo recorder inside the daemon's process (``exo daemon run --record``).

Each run prints its misses; the end prints each arm's total, its share of ticks, and the
ratio to ``none``. ``--cpu-split`` (default on >= 2 cores) keeps the daemon on CPU 0.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from exo_bench.local import free_port
from exo_bench.realtime_setup import add_realtime_arguments, laptop_side, other_cpus, place_motors
from exo_daemon.assembly import build_daemon
from exo_daemon.control.table_file import load_profile_table
from exo_daemon.network.node import DaemonNode
from exo_daemon.settings import ExoConfig, load_exo_config
from exo_daemon.simulation.backend import SimulatedMotors
from exo_daemon.simulation.walker import Treadmill
from exo_protocol.config_loader import build, to_dict

ARMS = ("none", "laptop", "exo")


def one_run(cfg: ExoConfig, arm: str, seconds: float, tmp: Path, laptop_cpus: set[int] | None) -> dict:
    """The daemon with its node for ``seconds`` in real time, recording as ``arm`` says."""
    endpoint = cfg.network.listen[0]
    out = tmp / f"{arm}-{time.monotonic_ns()}.mcap"
    with build_daemon(cfg, load_profile_table(), SimulatedMotors(cfg, Treadmill(1.0), realtime=True)) as dm:
        place_motors(dm, laptop_cpus)
        node = DaemonNode(cfg, dm.loop, dm.profile, tmp / "profiles.yaml").start()
        rec = None
        proc = None
        try:
            if arm == "exo":
                from exo_protocol.recording.recorder import Recorder

                rec = node.recorder = Recorder(out, compression="lz4").start()
            elif arm == "laptop":
                cmd = [sys.executable, "-m", "exo_protocol.cli", "recording", "run", "--out", str(out), "--connect", endpoint]
                proc = subprocess.Popen(
                    cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, preexec_fn=laptop_side(laptop_cpus)
                )
                assert proc.stdout is not None
                if not proc.stdout.readline().startswith("recording"):
                    raise RuntimeError("exo recording run did not start")
            dm.loop.supervisor.request_assist()
            st = dm.loop.run(seconds)
        finally:
            node.recorder = None
            if rec is not None:
                rec.close()
            if proc is not None:
                proc.send_signal(signal.SIGINT)
                proc.wait(timeout=20)
            node.close()
    messages = None
    if arm != "none" and out.exists():
        from exo_protocol.recording.reader import info

        messages = info(out).messages
        out.unlink()
    return {
        "arm": arm,
        "ticks": st.ticks,
        "misses": st.deadline_misses,
        "late_starts": getattr(st, "late_starts", None),
        "messages": messages,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo bench recording", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=20.0, help="s per run")
    ap.add_argument("--rounds", type=int, default=3, help="rounds of the three arms")
    ap.add_argument("--json", type=Path, default=None, help="also write every run as JSON here")
    add_realtime_arguments(ap, "the daemon's process on CPU 0, the recorder process and the simulated motors on the others")
    args = ap.parse_args(argv)
    d = to_dict(load_exo_config())
    d["control"]["realtime_priority"] = args.rt_priority
    laptop_cpus = None
    if args.cpu_split:
        laptop_cpus = other_cpus()
        d["control"]["cpu_affinity"] = [0]
        os.sched_setaffinity(0, {0})
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            order = ARMS[r % 3 :] + ARMS[: r % 3]
            for arm in order:
                d["network"]["listen"] = [f"tcp/127.0.0.1:{free_port()}"]
                cfg = build(ExoConfig, d)
                res = one_run(cfg, arm, args.seconds, Path(tmp), laptop_cpus)
                runs.append(res | {"round": r})
                extra = f", {res['messages']} messages recorded" if res["messages"] is not None else ""
                print(f"round {r + 1} {arm:>6}: {res['misses']} misses in {res['ticks']} ticks{extra}", file=sys.stderr, flush=True)
    print(f"\ndeadline misses at {cfg.control.rate_hz:g} Hz, {args.rounds} x {args.seconds:g} s per arm, arms alternated:")
    base = None
    for arm in ARMS:
        rs = [x for x in runs if x["arm"] == arm]
        ticks, misses = sum(x["ticks"] for x in rs), sum(x["misses"] for x in rs)
        share = 100 * misses / max(ticks, 1)
        if arm == "none":
            base = share
        ratio = "" if arm == "none" else f"; ratio to none {share / base:.2f}" if base else "; none had no miss"
        per = " / ".join(str(x["misses"]) for x in rs)
        label = {"none": "no recording", "laptop": "laptop-side recorder (own process, Zenoh)", "exo": "on-exo recorder (in the daemon)"}[
            arm
        ]
        print(f"  {label:<44} {misses:>5}/{ticks} ({share:.3f} %) per run {per}{ratio}")
    if args.json:
        args.json.write_text(json.dumps(runs, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

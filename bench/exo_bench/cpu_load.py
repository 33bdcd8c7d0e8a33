"""A plain CPU load, the control window of ``exo bench panel``.

``python -m exo_bench.cpu_load --share F --seconds S`` keeps the CPU it runs on busy for ``F``
of every 10 ms (a spin, then a sleep) for ``S`` seconds, then exits 0. Pinned where the
panel and its browsers ran and at their measured share, it shows how much of the daemon's
deadline misses with the panel open a busy laptop side causes on a shared machine, whatever
keeps it busy.
"""

from __future__ import annotations

import argparse
import time

PERIOD_S = 0.010


def spin(share: float, seconds: float, period_s: float = PERIOD_S) -> int:
    """Busy ``share`` (0..1) of each ``period_s`` for ``seconds``; returns the periods run."""
    if not 0.0 <= share <= 1.0:
        raise ValueError(f"share must be 0 to 1, got {share}")
    end = time.monotonic() + seconds
    periods = 0
    while True:
        start = time.monotonic()
        if start >= end:
            return periods
        while time.monotonic() - start < share * period_s:
            pass
        rest = period_s - (time.monotonic() - start)
        if rest > 0:
            time.sleep(rest)
        periods += 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m exo_bench.cpu_load", description=__doc__)
    ap.add_argument("--share", type=float, required=True, help="busy share of each 10 ms, 0 to 1")
    ap.add_argument("--seconds", type=float, required=True)
    args = ap.parse_args(argv)
    if not 0.0 <= args.share <= 1.0:
        ap.error(f"--share must be 0 to 1, got {args.share}")
    spin(args.share, args.seconds)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``exo bench NAME``: the benchmarks (entry-point group ``exo_pbbo.commands``)."""

from __future__ import annotations

import argparse
import importlib
import sys

from exo_protocol.cli import Command

#: ``exo bench NAME`` -> the benchmark's module (its ``main(argv)`` runs it)
BENCHMARKS: dict[str, str] = {
    "pbbo": "exo_bench.pbbo",
    "control": "exo_bench.control",
    "net": "exo_bench.network",
    "panel": "exo_bench.panel",
    "outdoor": "exo_bench.outdoor",
    "recording": "exo_bench.recording",
    "deploy": "exo_bench.deploy",
    "remote": "exo_bench.remote",
    "fleet": "exo_bench.fleet",
}


def bench_main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="exo bench", description="benchmarks that print their figures", add_help=False)
    ap.add_argument("which", nargs="?", choices=list(BENCHMARKS))  # its own --help is the benchmark's
    args, rest = ap.parse_known_args(argv)
    if args.which is None:
        asked = bool({"-h", "--help"} & set(rest))
        ap.print_usage(sys.stdout if asked else sys.stderr)
        print(f"benchmarks: {', '.join(BENCHMARKS)}; see `exo bench NAME --help`")
        return 0 if asked else 2
    return int(importlib.import_module(BENCHMARKS[args.which]).main(rest))


BENCH = Command("benchmarks that print their figures", "exo_bench.commands:bench_main")

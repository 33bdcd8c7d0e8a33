"""``exo``: the product's one command. Subcommands import their parts lazily."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="exo", description="exo-pbbo: personalized hip-exoskeleton assistance from A/B votes")
    sub = ap.add_subparsers(dest="cmd", required=True)
    bench = sub.add_parser("bench", help="benchmarks that print their figures")
    bench.add_argument("which", choices=["pbbo", "control", "net", "panel", "recording"])
    sub.add_parser("check-config", help="load and validate config/*.yaml, print what is wrong")
    sub.add_parser("daemon", help="the exo daemon (simulated exo by default); see `exo daemon --help`", add_help=False)
    sub.add_parser("demo", help="the whole product on the simulated exo: sessions at 3 speeds, then the outdoor route", add_help=False)
    sub.add_parser("recording", help="MCAP recordings: run (over Zenoh), info, export csv/parquet, hr (a Bluetooth strap)", add_help=False)
    sub.add_parser("study", help="a study's outcomes: synth, add (recording, metabolic, EMG), report WEARER", add_help=False)
    sub.add_parser("panel", help="the web panel (live plots, votes, e-stop; read-only observer view)", add_help=False)
    sub.add_parser("router", help="a Zenoh router (TLS, user/password, ACL from a config file)", add_help=False)
    sub.add_parser("session", help="preference sessions: run, list, show, export, report; see `exo session --help`", add_help=False)
    args, rest = ap.parse_known_args(argv)
    if args.cmd == "bench":
        if args.which == "pbbo":
            from bench.pbbo import main as bench_main
        elif args.which == "panel":
            from bench.panel import main as bench_main
        elif args.which == "net":
            from bench.network import main as bench_main
        elif args.which == "recording":
            from bench.recording import main as bench_main
        else:
            from bench.control import main as bench_main
        return bench_main(rest)
    if args.cmd == "demo":
        from exo.demo import main as demo_main

        return demo_main(rest)
    if args.cmd == "panel":
        from ui.cli import main as panel_main

        return panel_main(rest)
    if args.cmd == "router":
        from shared.zenoh_router import main as router_main

        return router_main(rest)
    if args.cmd == "recording":
        from study.cli import recording_main

        return recording_main(rest)
    if args.cmd == "study":
        from study.cli import study_main

        return study_main(rest)
    if args.cmd == "session":
        from pbbo.session.cli import main as session_main

        return session_main(rest)
    if args.cmd == "daemon":
        from daemon.cli import main as daemon_main

        return daemon_main(rest)
    if args.cmd == "check-config":
        from shared.config_loader import ConfigError

        try:
            from pbbo.settings import load_pbbo_config

            load_pbbo_config()
            from daemon.settings import load_exo_config, load_profile_table

            load_exo_config()
            load_profile_table()
        except ConfigError as err:
            print(f"config error: {err}", file=sys.stderr)
            return 2
        print("config OK")
        return 0
    return 1


if __name__ == "__main__":
    raise SystemExit(main())

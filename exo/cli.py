"""``exo``: the product's one command. Each subcommand is a module's ``main``, imported only
when it runs (the daemon's start never pays for the panel's imports)."""

from __future__ import annotations

import argparse
import faulthandler
import importlib
import os
import sys

#: subcommand -> ("module" whose ``main(argv)`` runs it, or "module:function"; help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("exo.demo", "the whole product on the simulated exo: sessions at 3 speeds, then the outdoor route"),
    "daemon": ("daemon.cli", "the exo daemon: run (as systemd does), sim (simulated exo), calibrate"),
    "motors": ("daemon.motors_cli", "bring-up: check the motors, zero the encoders; simulated motors to run a daemon against"),
    "assist": ("exo.assist", "turn assistance on or off, or reset a fault, from the laptop"),
    "session": ("pbbo.session.cli", "preference sessions: run, list, show, export, report"),
    "wearer": ("pbbo.session.wearer_cli", "wearers: list, add, edit, show, select (whose table assists), accept a session's profile"),
    "protocol": ("pbbo.session.protocol_cli", "a study protocol of timed conditions (No Exo, Assist Off, Assist On)"),
    "recording": ("study.cli:recording_main", "MCAP recordings: run (over Zenoh), info, export csv/parquet, hr (a Bluetooth strap)"),
    "study": ("study.cli:study_main", "a study's outcomes: synth, add (recording, metabolic, EMG), report WEARER"),
    "panel": ("ui.cli", "the web panel (live plots, votes, e-stop; read-only observer view)"),
    "router": ("shared.zenoh_router", "a Zenoh router (TLS, user/password, ACL from a config file)"),
    "check-config": ("exo.check_config", "load and validate config/*.yaml and say what is wrong"),
    "install": ("exo.install", "install the daemon on the exo's computer (user, config, systemd unit)"),
}
#: ``exo bench NAME`` -> the benchmark's module
BENCHMARKS: dict[str, str] = {
    "pbbo": "bench.pbbo",
    "control": "bench.control",
    "net": "bench.network",
    "panel": "bench.panel",
    "outdoor": "bench.outdoor",
    "recording": "bench.recording",
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="exo", description="exo-pbbo: personalized hip-exoskeleton assistance from A/B votes")
    sub = ap.add_subparsers(dest="cmd", required=True)
    bench = sub.add_parser("bench", help="benchmarks that print their figures; see `exo bench NAME --help`", add_help=False)
    bench.add_argument("which", nargs="?", choices=list(BENCHMARKS))  # its own --help is the benchmark's
    for name, (_, text) in COMMANDS.items():
        sub.add_parser(name, help=f"{text}; see `exo {name} --help`", add_help=False)
    args, rest = ap.parse_known_args(argv)
    if args.cmd == "daemon":  # the signal handlers before the daemon's heavy imports
        from daemon.stop_signals import StopSignals

        stop = StopSignals().install()
        return int(importlib.import_module("daemon.cli").main(rest, stop))
    if args.cmd == "bench" and args.which is None:
        asked = bool({"-h", "--help"} & set(rest))
        bench.print_usage(sys.stdout if asked else sys.stderr)
        print(f"benchmarks: {', '.join(BENCHMARKS)}; see `exo bench NAME --help`")
        return 0 if asked else 2
    target = BENCHMARKS[args.which] if args.cmd == "bench" else COMMANDS[args.cmd][0]
    module, _, function = target.partition(":")
    return int(getattr(importlib.import_module(module), function or "main")(rest))


def entry() -> int:
    """The ``exo`` command: :func:`main`, quiet when its reader goes away (``exo ... | head``)."""
    # A crash, or SIGABRT sent to a hung command, prints every thread's Python stack to
    # stderr (under systemd: the journal), so that a hang can be told apart from a wait.
    faulthandler.enable()
    try:
        try:
            code = main()
        finally:  # also when main exits through SystemExit (argparse's --help)
            sys.stdout.flush()
    except BrokenPipeError:
        # the reader closed the pipe: nothing more can be shown, and Python's own flush at
        # exit would print a traceback, so stdout goes to /dev/null first
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, as a shell reports it
    return code


if __name__ == "__main__":
    raise SystemExit(entry())

"""``exo``: the product's one command.

Its subcommands come from the installed distributions, the way python-can finds its
interfaces: each distribution names its commands under the entry-point group
``exo_pbbo.commands`` (``daemon = "exo_daemon.commands:DAEMON"``), each a :class:`Command`
whose ``target`` (``"module:function"``, called with the remaining arguments) is imported only
when it runs. The exo's computer, with only ``exo-daemon`` installed, therefore has
``exo daemon``, ``exo motors``, ``exo assist``, ... and none of the laptop's commands, and the
daemon's start never pays for the panel's imports.
"""

from __future__ import annotations

import argparse
import faulthandler
import importlib
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points

GROUP = "exo_pbbo.commands"


@dataclass(frozen=True)
class Command:
    """One ``exo NAME`` subcommand.

    ``target`` is ``"module:function"``; the function takes the arguments after ``NAME``
    (``list[str]``) and returns the exit status."""

    help: str
    target: str


def registered() -> dict[str, Command]:
    """Every installed ``exo`` subcommand by name, in the order the distributions list them."""
    found: dict[str, Command] = {}
    for ep in entry_points(group=GROUP):
        if ep.name in found:  # the same command from the workspace and a wheel: the first wins
            continue
        cmd = ep.load()
        if not isinstance(cmd, Command):
            raise TypeError(f"entry point {ep.name} = {ep.value} in {GROUP} is not an exo_protocol.cli.Command")
        found[ep.name] = cmd
    return found


def resolve(target: str) -> Callable[[list[str]], int]:
    """``"module:function"`` (``main`` if no function is named) -> the function."""
    module, _, function = target.partition(":")
    fn: Callable[[list[str]], int] = getattr(importlib.import_module(module), function or "main")
    return fn


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = registered()
    ap = argparse.ArgumentParser(prog="exo", description="exo-pbbo: personalized hip-exoskeleton assistance from A/B votes")
    sub = ap.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    for name, cmd in commands.items():
        sub.add_parser(name, help=f"{cmd.help}; see `exo {name} --help`", add_help=False)
    if not commands:
        print("exo: no command is installed (install exo-daemon on the exo, exo-pbbo on the laptop)", file=sys.stderr)
        return 2
    if argv and not argv[0].startswith("-") and argv[0] not in commands:
        known = ", ".join(commands)
        print(f"exo: no command {argv[0]!r} here (installed: {known}); the laptop's commands come with exo-pbbo", file=sys.stderr)
        return 2
    args, rest = ap.parse_known_args(argv)
    return int(resolve(commands[args.cmd].target)(rest))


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


if __name__ == "__main__":  # `python -m exo_protocol.cli`: the registry's Command is the imported module's
    from exo_protocol.cli import entry as _entry

    raise SystemExit(_entry())

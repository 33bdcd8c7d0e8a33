"""The ``exo`` subcommands of the exo's daemon (entry-point group ``exo_pbbo.commands``)."""

from __future__ import annotations

import importlib

from exo_protocol.cli import Command


def daemon_main(argv: list[str]) -> int:
    """``exo daemon``: the signal handlers first, before the daemon's heavy imports, so that
    SIGTERM at any moment of start-up is a clean stop."""
    from exo_daemon.stop_signals import StopSignals

    stop = StopSignals().install()
    return int(importlib.import_module("exo_daemon.cli").main(argv, stop))


DAEMON = Command(
    "the exo daemon: run (as systemd does), sim (simulated exo), calibrate, treadmill (the simulated belt's speed)",
    "exo_daemon.commands:daemon_main",
)
MOTORS = Command(
    "bring-up: check the motors, zero the encoders; simulated motors to run a daemon against", "exo_daemon.motors_cli:main"
)
ASSIST = Command("turn assistance on or off, or reset a fault, from the laptop", "exo_daemon.assist:main")
INSTALL = Command("install the daemon on the exo's computer (user, config, systemd unit)", "exo_daemon.install:main")
CHECK_CONFIG = Command("load and validate the config files and say what is wrong", "exo_daemon.check_config:main")

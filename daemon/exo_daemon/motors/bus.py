"""Opening the exo's CAN bus from ``can.*`` of ``exo.yaml``, with errors a person can act on."""

from __future__ import annotations

from collections.abc import Callable

import can

from exo_daemon.motors.socketcand import SocketcandBus, SocketcandError
from exo_daemon.settings import CanSettings


class BusUnavailable(RuntimeError):
    """The configured CAN bus cannot be opened; ``str()`` says what to check."""


def open_bus(c: CanSettings, cancelled: Callable[[], bool] | None = None) -> can.BusABC:
    """The python-can bus ``c`` names: ``socketcan`` on ``c.channel`` or ``socketcand`` at
    ``c.host:c.port`` (the bus of ``motors.backend: can``; :class:`SocketcandBus`, each step of
    its greeting within ``can.connect_timeout_s``). ``cancelled``: asked while waiting for the
    server, True gives up (a stop signal)."""
    try:
        if c.interface == "socketcan":
            return can.Bus(interface="socketcan", channel=c.channel, bitrate=c.bitrate)
        if c.interface == "socketcand":
            return SocketcandBus(c.channel, c.host, c.port, connect_timeout_s=c.connect_timeout_s, cancelled=cancelled)
    except SocketcandError as err:
        hint = "is the socketcand server (or `exo motors simulate`) running there?"
        raise BusUnavailable(f"cannot open the socketcand bus: {err}; {hint}") from None
    except (can.CanError, OSError, ValueError) as err:
        where = c.channel if c.interface == "socketcan" else f"{c.host}:{c.port} ({c.channel})"
        hint = (
            f"is {c.channel} up (`ip link show {c.channel}`) and the kernel's CAN support loaded?"
            if c.interface == "socketcan"
            else "is the socketcand server (or `exo motors simulate`) running there?"
        )
        raise BusUnavailable(f"cannot open the {c.interface} bus {where}: {err}; {hint}") from None
    raise BusUnavailable(f"can.interface {c.interface!r}: expected socketcan or socketcand")

"""Opening the exo's CAN bus from ``can.*`` of ``exo.yaml``, with errors a person can act on."""

from __future__ import annotations

import can

from exo_daemon.settings import CanSettings


class BusUnavailable(RuntimeError):
    """The configured CAN bus cannot be opened; ``str()`` says what to check."""


def open_bus(c: CanSettings) -> can.BusABC:
    """The python-can bus ``c`` names: ``socketcan`` on ``c.channel`` or ``socketcand`` at
    ``c.host:c.port`` (the bus of ``motors.backend: can``)."""
    try:
        if c.interface == "socketcan":
            return can.Bus(interface="socketcan", channel=c.channel, bitrate=c.bitrate)
        if c.interface == "socketcand":
            return can.Bus(interface="socketcand", host=c.host, port=c.port, channel=c.channel)
    except (can.CanError, OSError, ValueError) as err:
        where = c.channel if c.interface == "socketcan" else f"{c.host}:{c.port} ({c.channel})"
        hint = (
            f"is {c.channel} up (`ip link show {c.channel}`) and the kernel's CAN support loaded?"
            if c.interface == "socketcan"
            else "is the socketcand server (or `exo motors simulate`) running there?"
        )
        raise BusUnavailable(f"cannot open the {c.interface} bus {where}: {err}; {hint}") from None
    raise BusUnavailable(f"can.interface {c.interface!r}: expected socketcan or socketcand")

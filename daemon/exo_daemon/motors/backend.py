"""Motor backends: what the daemon drives, found by name the way python-can finds its interfaces.

A backend is a :class:`MotorBackend` subclass registered under the entry-point group
``exo_pbbo.motor_backends``; ``exo.yaml`` names the one to drive with ``motors.backend``
(:class:`exo_daemon.settings.MotorSettings`). It hands the daemon the python-can ``bus``, the
:class:`AK80Driver` over it, the ``clock`` the control loop runs on, and the annotators that
complete each tick's sample with what the replies cannot tell; :meth:`MotorBackend.close`
releases them. This distribution registers two:

* ``can``: :class:`CanMotors`, the AK80-9s on the CAN bus ``can.*`` names, on the wall clock;
* ``simulated``: :class:`exo_daemon.simulation.backend.SimulatedMotors`, the simulated exo in
  the daemon's process, with its truth (true interaction torque, true speed) as an annotator.

A backend's module is imported only when the config names it, so a daemon on ``can`` never
imports the simulation.
"""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from importlib.metadata import EntryPoint, entry_points
from typing import TYPE_CHECKING, Self

import can

from exo_daemon.control.clock import Clock, RealClock
from exo_daemon.control.observers import SampleAnnotator
from exo_daemon.motors.bus import open_bus
from exo_daemon.motors.can_ak80 import AK80Driver
from exo_protocol.config_loader import ConfigError

if TYPE_CHECKING:
    from exo_daemon.settings import ExoConfig

GROUP = "exo_pbbo.motor_backends"
KEY = "motors.backend"  # the config key that names the backend


class MotorBackend(ABC):
    """The motors the daemon drives: ``bus`` (python-can), ``driver`` (the two AK80-9s on it,
    addressed by leg) and ``clock`` (what the control loop's time and deadlines are)."""

    bus: can.BusABC
    driver: AK80Driver
    clock: Clock

    @classmethod
    @abstractmethod
    def from_config(cls, cfg: ExoConfig, *, legs_still: bool = False) -> Self:
        """The motors as ``cfg`` describes them, opened (``exo daemon run``, ``exo motors``).

        ``legs_still``: the wearer holds both legs straight and still, as for ``exo motors
        zero``; motors on a real wearer have nothing to do for it, a simulated wearer stands.
        """

    @property
    def annotators(self) -> list[SampleAnnotator]:
        """What completes each tick's sample before the observers see it (none by default)."""
        return []

    @abstractmethod
    def describe(self) -> str:
        """What the daemon is driving, in a few words (its start-up line)."""

    @abstractmethod
    def close(self) -> None:
        """Release the bus and whatever answers on it."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def motor_driver(cfg: ExoConfig, bus: can.BusABC, frame_times: bool) -> AK80Driver:
    """The driver of the two motors ``can.*`` names on ``bus``; ``frame_times``: judge the
    replies by the bus's receive times (wall clock only)."""
    c = cfg.can
    ids = {"left": c.left_motor_id, "right": c.right_motor_id}
    top = cfg.safety.max_joint_speed_rad_s
    return AK80Driver(bus, ids, c.limits(), c.master_id, top, frame_times=frame_times, directions=c.directions())


class CanMotors(MotorBackend):
    """The exo's AK80-9s on the CAN bus ``can.*`` names (socketcan on the exo's computer,
    socketcand to a remote adapter or ``exo motors simulate``), on the wall clock.
    Raises :class:`exo_daemon.motors.bus.BusUnavailable` if the bus cannot be opened."""

    def __init__(self, cfg: ExoConfig) -> None:
        self.can = cfg.can
        self.bus = open_bus(cfg.can)
        self.driver = motor_driver(cfg, self.bus, frame_times=True)
        self.clock = RealClock()

    @classmethod
    def from_config(cls, cfg: ExoConfig, *, legs_still: bool = False) -> Self:
        return cls(cfg)

    def describe(self) -> str:
        c = self.can
        return f"{c.interface} {c.channel}" + (f" at {c.host}:{c.port}" if c.interface == "socketcand" else "")

    def close(self) -> None:
        self.bus.shutdown()


@functools.cache
def _entry_points() -> dict[str, EntryPoint]:
    return {ep.name: ep for ep in entry_points(group=GROUP)}


def installed_backends() -> list[str]:
    """The names of the installed motor backends, sorted."""
    return sorted(_entry_points())


def backend_class(name: str | None) -> type[MotorBackend]:
    """The backend registered as ``name``; :class:`ConfigError` on ``motors.backend`` if none is
    (or ``name`` is None: not set), or if it cannot be loaded."""
    if name is None:
        raise ConfigError(KEY, f"not set: name the motors the daemon drives, one of {_listed()}")
    ep = _entry_points().get(name)
    if ep is None:
        raise ConfigError(KEY, unknown_backend(name))
    try:
        cls = ep.load()
    except Exception as err:  # a broken plug-in: say which, never a traceback
        raise ConfigError(KEY, f"the motor backend {name!r} ({ep.value}) cannot be loaded: {type(err).__name__}: {err}") from None
    if not (isinstance(cls, type) and issubclass(cls, MotorBackend)):
        raise ConfigError(KEY, f"the motor backend {name!r} ({ep.value}) is not a MotorBackend")
    return cls


def unknown_backend(name: str) -> str:
    """Why ``name`` names no backend: the installed ones listed."""
    return f"no motor backend {name!r} is installed: expected one of {_listed()}"


def _listed() -> str:
    return f"{', '.join(map(repr, installed_backends()))} (the entry points {GROUP})"


def open_motors(cfg: ExoConfig, *, legs_still: bool = False) -> MotorBackend:
    """The motors ``motors.backend`` names, opened from ``cfg`` (see :meth:`MotorBackend.from_config`)."""
    return backend_class(cfg.motors.backend).from_config(cfg, legs_still=legs_still)

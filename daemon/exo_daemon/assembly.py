"""Wiring: the daemon's parts from config, over the motors of a backend (:mod:`exo_daemon.motors.backend`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Generic, TypeVar

from exo_daemon.control.active_profile import ActiveProfile
from exo_daemon.control.loop import ControlLoop
from exo_daemon.control.observers import Observer
from exo_daemon.control.profile_table import ProfileTable
from exo_daemon.motors.backend import MotorBackend
from exo_daemon.motors.can_ak80 import AK80Driver
from exo_daemon.settings import ExoConfig

M = TypeVar("M", bound=MotorBackend)


@dataclass
class Daemon(Generic[M]):
    """The control loop and the active profile over ``motors``, which it owns."""

    loop: ControlLoop
    profile: ActiveProfile
    motors: M

    @property
    def driver(self) -> AK80Driver:
        return self.motors.driver

    def close(self) -> None:
        self.motors.close()

    def __enter__(self) -> Daemon[M]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def build_daemon(
    cfg: ExoConfig,
    table: ProfileTable,
    motors: M,
    observers: list[Observer] | None = None,
    mode: str = "table",
) -> Daemon[M]:
    """The daemon on ``motors`` (their driver, clock and annotators), starting in ``mode``
    (``table``, ``off``). The daemon owns the motors from here: they close with it, or at
    once if it cannot be built."""
    try:
        profile = ActiveProfile(table, mode=mode)
        loop = ControlLoop(
            control=cfg.control,
            gait=cfg.gait,
            safety=cfg.safety,
            actuator=cfg.actuator,
            dynamics=cfg.dynamics,
            driver=motors.driver,
            clock=motors.clock,
            profile=profile,
            observers=observers,
            annotators=motors.annotators,
        )
    except BaseException:
        motors.close()
        raise
    return Daemon(loop, profile, motors)

"""Wiring: build the daemon's parts from config, on the simulated exo or on real CAN."""

from __future__ import annotations

from dataclasses import dataclass

import can

from daemon.control.active_profile import ActiveProfile
from daemon.control.clock import RealClock, SimClock
from daemon.control.loop import ControlLoop
from daemon.control.profile_table import ProfileTable
from daemon.motors.can_ak80 import AK80Driver
from daemon.simulation.motors_process import SimulatedExoProcess
from daemon.simulation.simulated_exo import SimulatedExo
from daemon.simulation.walker import SpeedSchedule


@dataclass
class Daemon:
    loop: ControlLoop
    profile: ActiveProfile
    driver: AK80Driver
    bus: can.BusABC
    sim: SimulatedExo | SimulatedExoProcess | None = None

    def close(self) -> None:
        if self.sim is not None:
            self.sim.close()
        else:
            self.bus.shutdown()

    def __enter__(self) -> Daemon:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def build_daemon(
    cfg,
    table: ProfileTable,
    schedule: SpeedSchedule | None = None,
    realtime: bool = False,
    observers: list | None = None,
    mode: str = "table",
    pace: float | None = None,
) -> Daemon:
    """A daemon on the simulated exo (``cfg.can.interface == 'virtual'``) or on socketcan.

    ``schedule`` is the simulated wearer's speed (treadmill or route); ``realtime`` runs
    the loop on the wall clock instead of simulated time, with the motors in a child process
    (``simulation.realtime_motors: process``, see :mod:`daemon.simulation.motors_process`) or a thread; ``pace`` caps simulated time at
    that many simulated seconds per wall second (None: as fast as possible).
    """
    profile = ActiveProfile(table, cfg.safe_bounds, mode=mode)
    ids = {"left": cfg.can.left_motor_id, "right": cfg.can.right_motor_id}
    if cfg.can.interface == "virtual":
        if schedule is None:
            raise ValueError("the simulated exo needs a speed schedule (treadmill or route)")
        if realtime and cfg.simulation.realtime_motors == "process":
            sim = SimulatedExoProcess(cfg, schedule)
            clock = RealClock()
        else:
            sim = SimulatedExo(cfg, schedule)
            if realtime:
                sim.start_realtime()
                clock = RealClock()
            else:
                clock = SimClock(on_advance=sim.advance, pace=pace)
        bus = sim.open_bus()
        driver = AK80Driver(bus, ids, cfg.can.limits(), cfg.can.master_id)
        loop = ControlLoop(cfg, driver, clock, profile, observers=observers, truth=sim.truth)
        return Daemon(loop, profile, driver, bus, sim)
    bus = can.Bus(interface=cfg.can.interface, channel=cfg.can.channel, bitrate=cfg.can.bitrate)
    driver = AK80Driver(bus, ids, cfg.can.limits(), cfg.can.master_id)
    loop = ControlLoop(cfg, driver, RealClock(), profile, observers=observers)
    return Daemon(loop, profile, driver, bus, None)

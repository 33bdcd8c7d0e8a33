"""Wiring: build the daemon's parts from config, on the simulated exo or on real CAN."""

from __future__ import annotations

from dataclasses import dataclass

import can

from exo_daemon.control.active_profile import ActiveProfile
from exo_daemon.control.clock import Clock, RealClock, SimClock
from exo_daemon.control.loop import ControlLoop
from exo_daemon.control.observers import Observer, SampleAnnotator
from exo_daemon.control.profile_table import ProfileTable
from exo_daemon.motors.bus import open_bus
from exo_daemon.motors.can_ak80 import AK80Driver
from exo_daemon.settings import ExoConfig
from exo_daemon.simulation.backend import SimulationTruth
from exo_daemon.simulation.motors_process import SimulatedExoProcess
from exo_daemon.simulation.simulated_exo import SimulatedExo
from exo_daemon.simulation.walker import SpeedSchedule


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
    cfg: ExoConfig,
    table: ProfileTable,
    schedule: SpeedSchedule | None = None,
    realtime: bool = False,
    observers: list[Observer] | None = None,
    mode: str = "table",
    pace: float | None = None,
) -> Daemon:
    """A daemon on the simulated exo (``cfg.can.interface == 'virtual'``) or on socketcan.

    ``schedule`` is the simulated wearer's speed (treadmill or route); ``realtime`` runs
    the loop on the wall clock instead of simulated time, with the motors in a child process
    (``simulation.realtime_motors: process``, see :mod:`exo_daemon.simulation.motors_process`) or a thread; ``pace`` caps simulated time at
    that many simulated seconds per wall second (None: as fast as possible).
    """
    profile = ActiveProfile(table, cfg.safe_bounds, mode=mode)
    ids = {"left": cfg.can.left_motor_id, "right": cfg.can.right_motor_id}
    if cfg.can.interface == "virtual":
        if schedule is None:
            raise ValueError("the simulated exo needs a speed schedule (treadmill or route)")
        clock: Clock
        sim: SimulatedExo | SimulatedExoProcess
        if realtime and cfg.simulation.realtime_motors == "process":
            sim = SimulatedExoProcess(cfg, schedule)
            clock = RealClock()
        else:
            sim = in_process = SimulatedExo(cfg, schedule)
            if realtime:
                in_process.start_realtime()
                clock = RealClock()
            else:
                clock = SimClock(on_advance=in_process.advance, pace=pace)
        bus = sim.open_bus()
        driver = AK80Driver(bus, ids, cfg.can.limits(), cfg.can.master_id, cfg.safety.max_joint_speed_rad_s, frame_times=clock.realtime)
        loop = _loop(cfg, driver, clock, profile, observers, [SimulationTruth(sim.truth)])
        return Daemon(loop, profile, driver, bus, sim)
    bus = open_bus(cfg.can)
    driver = AK80Driver(bus, ids, cfg.can.limits(), cfg.can.master_id, cfg.safety.max_joint_speed_rad_s, frame_times=True)
    loop = _loop(cfg, driver, RealClock(), profile, observers, [])
    return Daemon(loop, profile, driver, bus, None)


def _loop(
    cfg: ExoConfig,
    driver: AK80Driver,
    clock: Clock,
    profile: ActiveProfile,
    observers: list[Observer] | None,
    annotators: list[SampleAnnotator],
) -> ControlLoop:
    """The control loop, each part given its own config section."""
    return ControlLoop(
        control=cfg.control,
        gait=cfg.gait,
        safety=cfg.safety,
        actuator=cfg.actuator,
        dynamics=cfg.dynamics,
        driver=driver,
        clock=clock,
        profile=profile,
        observers=observers,
        annotators=annotators,
    )

"""The simulated exo as a motor backend: ``motors.backend: simulated``, the default of every command.

:class:`SimulatedMotors` puts the motor emulator, hip plant and walker behind a python-can
bus (:mod:`exo_daemon.simulation.simulated_exo` in the daemon's process, or
:mod:`exo_daemon.simulation.motors_process` in a child process in real time) and picks the
clock: simulated time advanced by the loop's own sleeps, or the wall clock. What only a
simulation knows, the true interaction torque and the true walking speed, reaches the
samples through :class:`SimulationTruth`, an annotator the backend hands the loop.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Self, TypeVar

from exo_daemon.control.clock import RealClock, SimClock
from exo_daemon.control.observers import SampleAnnotator, TickSample
from exo_daemon.motors.backend import MotorBackend, motor_driver
from exo_daemon.settings import ExoConfig
from exo_daemon.simulation.motors_process import SimulatedExoProcess
from exo_daemon.simulation.outdoor_walk import Route
from exo_daemon.simulation.simulated_exo import SimulatedExo, Truth
from exo_daemon.simulation.walker import OutdoorRoute, SpeedSchedule, Standing, Treadmill

_T = TypeVar("_T")


class SimulationTruth:
    """Completes each sample with the simulation's truth: ``tau_true`` per leg (Nm, the
    strap's interaction torque on the thigh, flexion +) and ``speed_true`` (m/s, the simulated
    wearer's walking speed), as the plant stands when the tick publishes.

    ``truth()`` returns a :class:`~exo_daemon.simulation.simulated_exo.Truth`. The copy of
    the sample costs about 15 us per tick (development machine), after the tick's commands are sent.
    """

    def __init__(self, truth: Callable[[], Truth]) -> None:
        self.truth = truth

    def annotate(self, sample: TickSample) -> TickSample:
        t = self.truth()
        tau = t["tau_int"]
        legs = {leg: _with(s, tau_true=tau[leg]) for leg, s in sample.legs.items()}
        return _with(sample, legs=legs, speed_true=t["speed"])


def _with(obj: _T, **changes: object) -> _T:
    """A copy of the frozen dataclass ``obj`` with ``changes``: ``dataclasses.replace``
    without its per-field checks (about half its cost, on every simulated tick)."""
    new = object.__new__(type(obj))
    new.__dict__.update(obj.__dict__, **changes)
    return new


class SimulatedMotors(MotorBackend):
    """The simulated exo's motors, the wearer walking ``schedule`` (treadmill, route, standing).

    ``realtime``: on the wall clock, the motors in a child process
    (``simulation.realtime_motors: process``) or in a thread of this one (``thread``); else in
    simulated time, each of the loop's sleeps integrating the physics, at most ``pace``
    simulated seconds per wall second (None: as fast as possible). ``sim`` is the simulated
    exo itself (fault injection, the walker, the channel to listen on).
    """

    def __init__(self, cfg: ExoConfig, schedule: SpeedSchedule, *, realtime: bool = False, pace: float | None = None) -> None:
        self.schedule = schedule
        self.sim: SimulatedExo | SimulatedExoProcess
        if realtime and cfg.simulation.realtime_motors == "process":
            self.sim = SimulatedExoProcess(cfg, schedule)
            self.clock: RealClock | SimClock = RealClock()
        else:
            self.sim = in_process = SimulatedExo(cfg, schedule)
            if realtime:
                in_process.start_realtime()
                self.clock = RealClock()
            else:
                self.clock = SimClock(on_advance=in_process.advance, pace=pace)
        try:
            self.bus = self.sim.open_bus()
            self.driver = motor_driver(cfg, self.bus, frame_times=self.clock.realtime)
        except BaseException:
            self.sim.close()
            raise

    @classmethod
    def from_config(cls, cfg: ExoConfig, *, legs_still: bool = False) -> Self:
        """In real time, the wearer walking what ``simulation.walk`` says (or standing, ``legs_still``)."""
        sim = cfg.simulation
        schedule: SpeedSchedule
        if legs_still:
            schedule = Standing()
        elif sim.walk == "route":
            schedule = OutdoorRoute(sim.route_m)
        else:
            schedule = Treadmill(sim.speed_mps)
        return cls(cfg, schedule, realtime=True)

    @property
    def annotators(self) -> list[SampleAnnotator]:
        return [SimulationTruth(self.sim.truth)]

    @property
    def distance(self) -> float:
        """Metres the simulated wearer has walked."""
        return self.sim.distance

    def describe(self) -> str:
        s = self.schedule
        if isinstance(s, OutdoorRoute):
            return f"simulated exo, outdoor route ({s.length_m:g} m)"
        if isinstance(s, Route):
            return f"simulated exo, route {s.describe()}"
        if isinstance(s, Standing):
            return "simulated exo, the wearer standing"
        return f"simulated exo, treadmill at {s.speed_at(0.0):g} m/s"

    def close(self) -> None:
        self.sim.close()

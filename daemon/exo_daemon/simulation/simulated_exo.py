"""The simulated exo: motor emulator + hip plant + walker on python-can's ``virtual`` bus.

The daemon's driver and the emulator each open a ``virtual`` bus on the same channel,
so every command and reply is a real CAN frame through python-can (the virtual
interface works across threads of one process, so the simulated motors live in the
daemon's process). Two ways to run:

* simulated time: give the loop ``SimClock(on_advance=sim.advance)``; each "sleep"
  answers the pending frames and integrates the physics, faster than real time;
* real time: :meth:`start_realtime` runs the emulator in a thread that answers frames as
  they arrive and integrates the physics up to the wall clock.
"""

from __future__ import annotations

import copy
import itertools
import os
import queue
import threading
import time
from typing import TYPE_CHECKING, TypedDict

import can
from can.interfaces.virtual import VirtualBus

from exo_daemon.simulation.motor_emulator import EmulatedMotor, MotorEmulator
from exo_daemon.simulation.outdoor_walk import walker_for
from exo_daemon.simulation.walker import SpeedSchedule

if TYPE_CHECKING:
    from exo_daemon.settings import ExoConfig

_channel_ids = itertools.count()


class SimBus(VirtualBus):
    """python-can's virtual bus without its per-recipient ``deepcopy`` of each frame.

    A frame is copied with ``copy.copy`` (a new :class:`can.Message` with its own data) and
    stamped per recipient as the virtual bus does; ``deepcopy``'s generic machinery was a
    sixth of a simulated tick (two frames each way per 1 kHz tick). The queues, their
    locks and every other behaviour are the virtual bus's, so other buses on the channel
    (a listener, a second daemon's driver) hear the same frames.
    """

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        all_sent = True
        for bus_queue in self.channel:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            m = copy.copy(msg)
            m.timestamp = timestamp
            m.channel = self.channel_id
            m.is_rx = bus_queue is not self.queue
            try:
                bus_queue.put(m, block=True, timeout=timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")


class Truth(TypedDict):
    """The simulation's truth now: the strap's interaction torque on each thigh (Nm, flexion +,
    by leg) and the simulated wearer's walking speed (m/s)."""

    tau_int: dict[str, float]
    speed: float


class SimulatedExo:
    def __init__(self, cfg: ExoConfig, schedule: SpeedSchedule) -> None:
        self.cfg = cfg
        # A private channel per instance: virtual channels are global to the process.
        self.channel = f"{cfg.can.channel}-{next(_channel_ids)}"
        self.walker = walker_for(schedule, cfg.gait, cfg.simulation.stride_cv, cfg.simulation.seed)
        self._emu_bus = SimBus(channel=self.channel, receive_own_messages=False)
        ids = {"left": cfg.can.left_motor_id, "right": cfg.can.right_motor_id}
        self.emulator = MotorEmulator(self._emu_bus, ids, cfg.can.limits(), self.walker, cfg, cfg.can.master_id)
        self._buses: list[can.BusABC] = [self._emu_bus]
        self._thread: threading.Thread | None = None
        self._running = False
        self._lock = threading.Lock()

    def open_bus(self) -> can.BusABC:
        """A bus for the daemon's driver on the simulated exo's channel."""
        bus = SimBus(channel=self.channel, receive_own_messages=False)
        self._buses.append(bus)
        return bus

    def advance(self, dt: float) -> None:
        """Simulated-time step: answer pending frames, then integrate ``dt`` seconds."""
        self.emulator.service()
        self.emulator.advance(dt)

    def truth(self) -> Truth:
        return {"tau_int": {m.leg: m.tau_int for m in self.emulator.motors.values()}, "speed": self.walker.speed}

    @property
    def distance(self) -> float:
        """Metres walked by the simulated wearer."""
        return self.walker.distance

    def motor(self, leg: str) -> EmulatedMotor:
        return self.emulator.by_leg[leg]

    # --- real time --------------------------------------------------------------------
    def start_realtime(self) -> None:
        self._running = True
        self._thread = threading.Thread(target=self._realtime, name="sim-exo", daemon=True)
        self._thread.start()

    def _realtime(self) -> None:
        prio = self.cfg.control.realtime_priority
        if prio > 1:  # the motors are hardware: they must not wait behind the panel or a browser
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio - 1))
            except OSError:
                pass
        last = time.monotonic()
        while self._running:
            msg = self._emu_bus.recv(timeout=0.002)
            now = time.monotonic()
            if now > last:
                self.emulator.advance(now - last)
                last = now
            if msg is not None:
                self.emulator.handle(msg)

    def close(self) -> None:
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        for bus in self._buses:
            bus.shutdown()
        self._buses.clear()

    def __enter__(self) -> SimulatedExo:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

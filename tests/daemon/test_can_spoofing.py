"""A node on the CAN bus sending as a dead motor: what the driver and the supervisor catch, and how fast.

The right motor stops replying (its emulator drops them); a forger on the same bus sends
replies with its id. Real frames through python-can's virtual bus, simulated time.
"""

from __future__ import annotations

import can
import pytest

from exo_daemon.assembly import build_daemon
from exo_daemon.control.observers import Recorder
from exo_daemon.control.table_file import load_profile_table
from exo_daemon.motors.can_ak80 import pack_mit_reply
from exo_daemon.motors.reply_plausibility import ReplyCheck
from exo_daemon.settings import load_exo_config
from exo_daemon.simulation.backend import SimulatedMotors
from exo_daemon.simulation.walker import Treadmill

CFG = load_exo_config()
T_FORGE = 4.0  # s: the motor dies and the forger starts


class Forger:
    """An observer that, after ``T_FORGE``, silences the right motor and sends forged replies."""

    def __init__(self, dm, kind: str) -> None:
        self.dm, self.kind = dm, kind
        self.bus = can.Bus(interface="virtual", channel=dm.motors.sim.channel, receive_own_messages=False)
        self.last: tuple[float, float] | None = None
        self.n = 0

    def offer(self, sample) -> None:
        right = self.dm.motors.sim.emulator.by_leg["right"]
        if sample.t < T_FORGE:
            self.last = (sample.legs["right"].q, sample.legs["right"].qd)
            return
        right.drop_replies = True
        q, qd = self.last
        self.n += 1
        if self.kind == "replay":  # one plausible reply per command, the angle held
            frames = [(q, 0.0)]
        elif self.kind == "random":
            frames = [(q + (0.3 if self.n % 2 else -0.3), 0.0)]
        elif self.kind == "chatter":  # several replies per command
            frames = [(q, 0.0)] * 3
        else:  # "velocity": an angle that stands still but a velocity that says it moves
            frames = [(q, 4.0)]
        for angle, vel in frames:
            data = pack_mit_reply(right.motor_id, angle, vel, 0.0, 25.0, 0, CFG.can.limits())
            self.bus.send(can.Message(arbitration_id=CFG.can.master_id, data=data, is_extended_id=False))

    def close(self) -> None:
        self.bus.shutdown()


@pytest.mark.parametrize(
    ("kind", "why", "within_s"),
    [
        ("random", "angle jumped", 0.05),
        ("chatter", "more replies than commands", 0.05),
        ("velocity", "reported while the angle moves", 0.1),
        ("replay", "right hip angle frozen", CFG.safety.frozen_joint_s + 0.5),
    ],
)
def test_forged_replies_of_a_dead_motor_fault_the_daemon(kind, why, within_s):
    rec = Recorder()
    with build_daemon(CFG, load_profile_table(), SimulatedMotors(CFG, Treadmill(1.0)), observers=[rec]) as dm:
        forger = Forger(dm, kind)
        dm.loop.observers.insert(0, forger)
        dm.loop.supervisor.request_assist()
        try:
            dm.loop.run(T_FORGE + within_s + 1.0)
        finally:
            forger.close()
    before = [s for s in rec.samples if s.t < T_FORGE]
    assert all(s.state == "assist" for s in before if s.t > 1.0), "no fault before the forger starts"
    faulted = [s for s in rec.samples if s.t >= T_FORGE and s.state == "fault"]
    assert faulted, f"{kind}: never caught"
    assert faulted[0].t - T_FORGE <= within_s, f"{kind}: caught after {faulted[0].t - T_FORGE:.3f} s"
    assert any(why in f for f in faulted[0].faults), faulted[0].faults
    assert max(abs(s.legs["right"].u) for s in rec.samples if s.t > faulted[0].t + 0.02) < 1e-9  # zero torque after


def test_replies_that_arrive_late_together_are_one_per_command_but_extra_ones_are_not() -> None:
    late = ReplyCheck(max_speed_rad_s=10.0)
    for _ in range(300):  # a bus process starved for 300 ms
        late.command_sent()
    for i in range(300):
        late.reply(1.0 + i * 1e-5, 0.0, 0.0)
    assert late.anomaly == ""

    forged = ReplyCheck(max_speed_rad_s=10.0)
    for _ in range(30):
        forged.command_sent()
    for i in range(33):
        forged.reply(1.0 + i * 1e-3, 0.0, 0.0)
    assert "more replies than commands" in forged.anomaly


def test_replies_that_queued_behind_a_late_one_are_not_a_jump_but_a_forged_angle_is() -> None:
    queued = ReplyCheck(max_speed_rad_s=20.0)
    for t, angle in ((1.0, 0.40), (1.0004, 0.451)):  # measured 2.5 ms apart, arrived 0.4 ms apart
        queued.command_sent()
        queued.reply(t, angle, 0.0)
    assert queued.anomaly == ""
    forged = ReplyCheck(max_speed_rad_s=20.0)
    for t, angle in ((1.0, 0.40), (1.001, 0.70)):
        forged.command_sent()
        forged.reply(t, angle, 0.0)
    assert "angle jumped" in forged.anomaly

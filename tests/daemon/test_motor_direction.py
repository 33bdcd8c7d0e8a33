"""A motor mounted mirrored (``can.left_direction`` / ``can.right_direction``: -1): the driver
turns its replies and commands into the joint's convention (flexion +), so the daemon above it
walks the same as with both motors the same way round."""

import dataclasses

import can
import numpy as np
import pytest
import yaml

from exo_daemon.assembly import build_daemon
from exo_daemon.control.observers import Recorder
from exo_daemon.control.table_file import load_profile_table
from exo_daemon.motors.can_ak80 import AK80Driver, pack_mit_reply, unpack_mit_command
from exo_daemon.settings import load_exo_config
from exo_daemon.simulation.backend import SimulatedMotors
from exo_daemon.simulation.walker import Treadmill
from exo_protocol.config_loader import ConfigError

CFG = load_exo_config()
LIM = CFG.can.limits()


def test_a_mirrored_motors_replies_and_commands_are_turned_into_the_joints_convention():
    with (
        can.Bus(interface="virtual", channel="t-mirror", receive_own_messages=False) as motors,
        can.Bus(interface="virtual", channel="t-mirror", receive_own_messages=False) as host,
    ):
        drv = AK80Driver(host, {"left": 1, "right": 2}, LIM, master_id=0, directions={"right": -1})
        motors.send(can.Message(arbitration_id=0, data=pack_mit_reply(1, 0.3, 1.5, 2.0, 30, 0, LIM), is_extended_id=False))
        motors.send(can.Message(arbitration_id=0, data=pack_mit_reply(2, 0.3, 1.5, 2.0, 30, 0, LIM), is_extended_id=False))
        assert drv.poll(now=1.0) == 2
        left, right = drv.status["left"].last, drv.status["right"].last
        assert (left.position, left.velocity, left.torque) == pytest.approx((0.3, 1.5, 2.0), abs=0.03)
        assert (right.position, right.velocity, right.torque) == pytest.approx((-0.3, -1.5, -2.0), abs=0.03)
        drv.send_torque("right", 4.5)
        drv.send_torque("left", 4.5)
        sent = {m.arbitration_id: unpack_mit_command(bytes(m.data), LIM)[4] for m in (motors.recv(timeout=1), motors.recv(timeout=1))}
        assert sent[2] == pytest.approx(-4.5, abs=0.01) and sent[1] == pytest.approx(4.5, abs=0.01)
    for bad in ({"right": 0}, {"right": 2}, {"middle": -1}):
        with pytest.raises(ValueError, match="directions must be"):
            AK80Driver(host, {"left": 1, "right": 2}, LIM, directions=bad)


def _walk(right_direction: int) -> tuple[list, SimulatedMotors]:
    cfg = dataclasses.replace(CFG, can=dataclasses.replace(CFG.can, right_direction=right_direction))
    rec = Recorder()
    motors = SimulatedMotors(cfg, Treadmill(1.0))
    with build_daemon(cfg, load_profile_table(), motors, observers=[rec]) as dm:
        dm.loop.supervisor.request_assist()
        dm.loop.run(6.0)
    return [s for s in rec.samples if s.t > 3.0 and s.state == "assist" and s.phase is not None], motors


@pytest.mark.slow
def test_a_simulated_exo_with_its_right_motor_mirrored_walks_and_is_assisted_as_with_it_the_same_way_round():
    same, _ = _walk(1)
    mirrored, motors = _walk(-1)
    assert len(mirrored) > 300 and len(same) > 300
    for samples in (same, mirrored):
        q = np.array([s.legs["right"].q for s in samples])
        tau_d = np.array([s.legs["right"].tau_d for s in samples])
        true = np.array([s.legs["right"].tau_true for s in samples])
        qd = np.array([s.legs["right"].qd for s in samples])
        assert q.max() > 0.2 and q.min() < 0.0  # flexion positive: the thigh swings forward to about +0.4 rad
        assert np.corrcoef(true, tau_d)[0, 1] > 0.9  # the torque follows, sign and all
        assert np.mean(true * qd) > 1.0  # and helps (W into the hip)
    # On the bus the mirrored motor hears the opposite of what the joint wants.
    emulated = motors.sim.emulator.by_leg["right"]
    assert emulated.direction == -1
    u = mirrored[-1].legs["right"].u
    assert abs(u) < 0.05 or np.sign(emulated.last_command[4]) == -np.sign(u)


def test_a_motor_direction_other_than_plus_or_minus_one_is_refused_naming_the_key(tmp_path):
    p = tmp_path / "exo.yaml"
    for bad in (0, 2, "-1", None):
        p.write_text(yaml.safe_dump({"can": {"right_direction": bad}}))
        with pytest.raises(ConfigError, match="can.right_direction"):
            load_exo_config(p)
    assert CFG.can.directions() == {"left": 1, "right": 1}

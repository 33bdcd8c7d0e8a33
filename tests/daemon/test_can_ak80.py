import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from exo_daemon.motors.can_ak80 import (
    ENTER_MOTOR_MODE,
    EXIT_MOTOR_MODE,
    SET_ZERO,
    AK80Driver,
    FrameDecodeError,
    MotorLimits,
    pack_mit_command,
    pack_mit_reply,
    unpack_mit_command,
    unpack_mit_reply,
)

LIM = MotorLimits()


def test_zero_command_bytes_worked_by_hand():
    # p: (0+12.5)*65535/25 = 32767.5 -> 32767 = 7FFF; v: 50*4095/100 = 2047.5 -> 7FF; kp = kd = 0; t -> 7FF
    assert pack_mit_command(0, 0, 0, 0, 0, LIM).hex(" ") == "7f ff 7f f0 00 00 07 ff"


def test_limits_and_clamping_bytes():
    # Everything at its maximum: p FFFF, v FFF, kp FFF, kd FFF, t FFF
    assert pack_mit_command(12.5, 50, 500, 5, 18, LIM).hex(" ") == "ff ff ff ff ff ff ff ff"
    # Beyond the limits clamps, never wraps
    assert pack_mit_command(99, 999, 9999, 99, 99, LIM) == pack_mit_command(12.5, 50, 500, 5, 18, LIM)
    assert pack_mit_command(-99, -999, -5, -5, -99, LIM).hex(" ") == "00 00 00 00 00 00 00 00"
    # t = +9 Nm: (27)*4095/36 = 3071.25 -> 3071 = BFF; with kd = 2.5: 2047.5 -> 7FF
    assert pack_mit_command(0, 0, 0, 2.5, 9.0, LIM).hex(" ") == "7f ff 7f f0 00 7f fb ff"


def test_nan_is_refused():
    with pytest.raises(ValueError):
        pack_mit_command(0, 0, 0, 0, float("nan"), LIM)


def test_reply_decoding_by_hand():
    r = unpack_mit_reply(bytes.fromhex("01 7f ff 7f f7 ff 28 02"), LIM)
    assert r.motor_id == 1 and r.temperature == 40 and r.error == 2
    assert r.position == pytest.approx(-12.5 + 32767 * 25 / 65535)
    assert r.velocity == pytest.approx(-50 + 2047 * 100 / 4095)
    assert r.torque == pytest.approx(-18 + 2047 * 36 / 4095)
    six = unpack_mit_reply(bytes.fromhex("02 ff ff ff ff ff"), LIM)
    assert six.motor_id == 2 and six.position == pytest.approx(12.5) and six.torque == pytest.approx(18) and six.error == 0
    with pytest.raises(FrameDecodeError):
        unpack_mit_reply(b"\x01\x02\x03", LIM)
    with pytest.raises(FrameDecodeError):
        unpack_mit_command(ENTER_MOTOR_MODE, LIM)


@given(
    p=st.floats(-12.5, 12.5),
    v=st.floats(-50, 50),
    kp=st.floats(0, 500),
    kd=st.floats(0, 5),
    t=st.floats(-18, 18),
)
def test_command_round_trip_within_one_lsb(p, v, kp, kd, t):
    p2, v2, kp2, kd2, t2 = unpack_mit_command(pack_mit_command(p, v, kp, kd, t, LIM), LIM)
    assert abs(p2 - p) <= 25 / 65535 + 1e-9
    assert abs(v2 - v) <= 100 / 4095 + 1e-9
    assert abs(kp2 - kp) <= 500 / 4095 + 1e-9
    assert abs(kd2 - kd) <= 5 / 4095 + 1e-9
    assert abs(t2 - t) <= 36 / 4095 + 1e-9


@given(p=st.floats(-12.5, 12.5), v=st.floats(-50, 50), t=st.floats(-18, 18), temp=st.integers(0, 255), err=st.integers(0, 6))
def test_reply_round_trip(p, v, t, temp, err):
    r = unpack_mit_reply(pack_mit_reply(2, p, v, t, temp, err, LIM), LIM)
    assert r.motor_id == 2 and r.temperature == temp and r.error == err
    assert abs(r.position - p) <= 25 / 65535 + 1e-9 and abs(r.torque - t) <= 36 / 4095 + 1e-9


def test_driver_demuxes_two_motors_skips_error_and_foreign_frames():
    with (
        can.Bus(interface="virtual", channel="t-demux", receive_own_messages=False) as motors,
        can.Bus(interface="virtual", channel="t-demux", receive_own_messages=False) as host,
    ):
        drv = AK80Driver(host, {"left": 1, "right": 2}, LIM, master_id=0)
        motors.send(can.Message(arbitration_id=0, data=pack_mit_reply(2, 1.0, 0, 3.0, 30, 0, LIM), is_extended_id=False))
        motors.send(can.Message(arbitration_id=0, data=pack_mit_reply(1, -1.0, 0, -2.0, 31, 0, LIM), is_extended_id=False))
        motors.send(can.Message(is_error_frame=True, arbitration_id=0, data=b"\x00" * 8))
        motors.send(can.Message(arbitration_id=0x123, data=b"\x01" * 8, is_extended_id=False))
        motors.send(can.Message(arbitration_id=0, data=pack_mit_reply(7, 0, 0, 0, 0, 0, LIM), is_extended_id=False))
        motors.send(can.Message(arbitration_id=0, data=b"\x01\x02", is_extended_id=False))
        assert drv.poll(now=5.0) == 2
        assert drv.status["left"].last.position == pytest.approx(-1.0, abs=1e-3)
        assert drv.status["right"].last.torque == pytest.approx(3.0, abs=0.01)
        assert drv.health.error_frames == 1 and drv.health.foreign_frames == 2 and drv.health.bad_frames == 1
        assert drv.reply_age("left", 5.5) == pytest.approx(0.5)
        # Commands: torque with Kp = Kd = 0 to each motor's id; special frames
        drv.send_torque("right", 4.5)
        msg = motors.recv(timeout=1)
        assert msg.arbitration_id == 2
        p, v, kp, kd, t = unpack_mit_command(bytes(msg.data), LIM)
        assert kp == 0 and kd == 0 and t == pytest.approx(4.5, abs=0.01)
        drv.enter_motor_mode()
        drv.exit_motor_mode()
        drv.set_zero()
        frames = [motors.recv(timeout=1) for _ in range(6)]
        assert [(f.arbitration_id, bytes(f.data)) for f in frames] == [
            (1, ENTER_MOTOR_MODE),
            (2, ENTER_MOTOR_MODE),
            (1, EXIT_MOTOR_MODE),
            (2, EXIT_MOTOR_MODE),
            (1, SET_ZERO),
            (2, SET_ZERO),
        ]


class _BusOff(can.BusABC):
    def __init__(self):
        super().__init__(channel="x")

    def send(self, msg, timeout=None):
        raise can.CanOperationError("bus-off")

    def _recv_internal(self, timeout):
        return None, False


def test_send_errors_are_counted_not_raised():
    drv = AK80Driver(_BusOff(), {"left": 1, "right": 2}, LIM)
    assert drv.send_torque("left", 1.0) is False
    drv.send_torque("left", 1.0)
    assert drv.health.consecutive_send_errors == 2 and "bus-off" in drv.health.last_error


def test_duplicate_motor_ids_refused():
    with pytest.raises(ValueError, match="distinct"):
        AK80Driver(_BusOff(), {"left": 1, "right": 1}, LIM)

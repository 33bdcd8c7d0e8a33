"""The real-time simulated motors in their own process, reached over can_frame datagrams or socketcand."""

import socket
import struct
import time

import can
import pytest

from exo_bench.deadline_floor import measure_floor
from exo_daemon.assembly import build_daemon
from exo_daemon.control.run_summary import RunSummary
from exo_daemon.control.table_file import load_profile_table
from exo_daemon.motors.can_ak80 import AK80Driver
from exo_daemon.settings import load_exo_config
from exo_daemon.simulation.backend import SimulatedMotors
from exo_daemon.simulation.can_datagram import CAN_ERR_FLAG, DatagramCanBus, bus_pair
from exo_daemon.simulation.motors_process import SimulatedExoProcess
from exo_daemon.simulation.walker import Treadmill
from tests.helpers import realtime_as_deployed

CFG = load_exo_config()


def _cfg_with(**simulation):
    from exo_daemon.settings import ExoConfig
    from exo_protocol.config_loader import build, to_dict

    d = to_dict(CFG)
    d["simulation"].update(simulation)
    return build(ExoConfig, d)


@pytest.mark.parametrize(
    ("transport", "bus_class", "poll_s"),
    [("datagram", "DatagramCanBus", 0.00025), ("datagram", "DatagramCanBus", 0.0), ("socketcand", "SocketCanDaemonBus", 0.00025)],
)
def test_motor_process_answers_both_motors(transport, bus_class, poll_s):
    with SimulatedExoProcess(_cfg_with(motors_poll_s=poll_s), Treadmill(1.0), transport=transport) as sim:
        bus = sim.open_bus()
        assert type(bus).__name__ == bus_class
        ids = {"left": CFG.can.left_motor_id, "right": CFG.can.right_motor_id}
        drv = AK80Driver(bus, ids, CFG.can.limits(), CFG.can.master_id)
        drv.enter_motor_mode()
        deadline = time.monotonic() + 5.0

        def followed() -> bool:  # 20 replies each, the last ones after the current loop settled
            st = drv.status
            return all(st[leg].replies >= 20 for leg in ids) and st["left"].last.torque > 0.5 and st["right"].last.torque < -0.5

        while time.monotonic() < deadline and not followed():
            drv.send_torque("left", 1.0)
            drv.send_torque("right", -1.0)
            time.sleep(0.002)
            drv.poll(time.monotonic())
        assert all(drv.status[leg].replies >= 20 for leg in ids)
        left, right = drv.status["left"].last, drv.status["right"].last
        assert (left.motor_id, right.motor_id) == (1, 2)
        assert left.torque > 0.5 and right.torque < -0.5  # the emulated current loop follows the commands
        truth = sim.truth()
        assert truth["speed"] == 1.0 and sim.distance > 0.0
        drv.exit_motor_mode()
    assert sim._proc.poll() is not None  # the child has exited


class StopWhenSettled:
    """Stops the loop once ``summary`` holds 1 s of settled, fully assisted ticks: the walking
    gate's 3 strides and ramp, then 1 s, about 9 s in all, longer on a loaded machine."""

    def __init__(self, summary: RunSummary, stop) -> None:
        self.summary, self.stop = summary, stop

    def offer(self, _sample: object) -> None:
        if self.summary.settled_ticks >= 1000:
            self.stop()


@pytest.mark.slow
def test_realtime_daemon_assists_with_motors_in_a_process():
    summary = RunSummary(settle_s=1.0)
    cfg = realtime_as_deployed(CFG)
    with build_daemon(cfg, load_profile_table(), SimulatedMotors(cfg, Treadmill(1.0), realtime=True), observers=[summary]) as dm:
        dm.loop.observers.append(StopWhenSettled(summary, dm.loop.request_stop))
        dm.loop.supervisor.request_assist()
        dm.loop.run(60.0)  # a bound: stopped once enough is settled
        assert dm.driver.health.send_errors == 0
    fig = summary.figures()
    assert fig["states"].get("assist", 0) > 1000
    assert fig["rmse_true_vs_desired_nm"] < 0.5  # real time on a shared machine: loose, the simulated-time tests are strict


@pytest.mark.parametrize("transport", ["datagram", "socketcand"])
def test_send_to_a_dead_motor_process_is_counted_not_raised(transport):
    sim = SimulatedExoProcess(CFG, Treadmill(1.0), transport=transport)
    bus = sim.open_bus()
    drv = AK80Driver(bus, {"left": 1, "right": 2}, CFG.can.limits(), 0)
    sim._proc.kill()
    sim._proc.wait()
    for _ in range(50):
        drv.send_torque("left", 0.0)
        drv.poll(0.0)
    assert drv.health.send_errors > 0 or drv.health.recv_errors > 0
    sim.close()
    assert isinstance(bus, can.BusABC)


def test_machine_floor_counts_ticks():
    f = measure_floor(0.001, 0.0001, 0.3)
    # At most one tick per 1 ms deadline in 0.3 s; fewer when a loaded machine skips deadlines.
    assert 0 < f["ticks"] <= 301 and 0.0 <= f["deadline_miss_pct"] <= 100.0
    assert len(f["work_s"]) == f["ticks"] and 0 < f["work_us_median"] <= f["work_us_p99"]


def test_floor_work_is_calibrated_to_the_busy_time():
    from exo_bench.deadline_floor import calibrate_work

    # A machine whose step takes 0.1 us, with one slow outlier per 10 trials: the median ignores it.
    timings = iter([1000 * 1e-7 * (50 if i % 10 == 0 else 1) for i in range(400)])
    assert calibrate_work(400e-6, trials=200, time_work=lambda n: next(timings)) == 4000
    assert calibrate_work(50e-6, trials=200, time_work=lambda n: next(timings)) == 500
    assert calibrate_work(1e-9, trials=3, time_work=lambda n: 1.0) == 1  # never zero steps


def test_unknown_transport_names_the_key():
    with pytest.raises(ValueError, match="realtime_transport"):
        SimulatedExoProcess(CFG, Treadmill(1.0), transport="carrier-pigeon")


def test_datagram_bus_carries_linux_can_frames_both_ways():
    a, b = bus_pair()
    with a, b:
        a.send(can.Message(arbitration_id=0x001, data=bytes([0x7F, 0xFF, 0x7F, 0xF0, 0, 0, 0x08, 0x00]), is_extended_id=False))
        got = b.recv(timeout=1.0)
        assert (got.arbitration_id, got.is_extended_id, got.dlc) == (0x001, False, 8)
        assert bytes(got.data) == bytes([0x7F, 0xFF, 0x7F, 0xF0, 0, 0, 0x08, 0x00])
        b.send(can.Message(arbitration_id=0x1ABCDE0, data=b"\x01\x02", is_extended_id=True))
        got = a.recv(timeout=1.0)
        assert (got.arbitration_id, got.is_extended_id, bytes(got.data)) == (0x1ABCDE0, True, b"\x01\x02")
        assert a.recv(timeout=0.0) is None  # nothing more: no blocking, no phantom frame
        # The bytes on the socket are exactly Linux's struct can_frame: id, len, pad, res0, len8_dlc, 8 data.
        a.send(can.Message(arbitration_id=0x123, data=b"\xaa", is_extended_id=False))
        raw = b.socket.recv(64)
        assert raw == struct.pack("=IB2xB8s", 0x123, 1, 1, b"\xaa")


def test_datagram_bus_flags_error_frames_and_refuses_malformed_ones():
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    with DatagramCanBus(ours) as bus:
        theirs.send(struct.pack("=IB3x8s", CAN_ERR_FLAG | 0x40, 8, bytes(8)))  # a bus-off error frame
        msg = bus.recv(timeout=1.0)
        assert msg.is_error_frame
        theirs.send(b"\x01\x02\x03")  # not a can_frame
        with pytest.raises(can.CanOperationError, match="16 bytes"):
            bus.recv(timeout=1.0)
        theirs.send(struct.pack("=IB3x8s", 0x001, 12, bytes(8)))  # classic CAN has at most 8 bytes
        with pytest.raises(can.CanOperationError, match="at most 8"):
            bus.recv(timeout=1.0)
        theirs.close()
        with pytest.raises(can.CanOperationError, match="closed"):
            bus.recv(timeout=1.0)
        with pytest.raises(can.CanOperationError, match="send failed"):
            bus.send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))


def test_datagram_bus_full_buffer_is_a_can_error_not_a_hang():
    a, b = bus_pair()
    with a, b:
        msg = can.Message(arbitration_id=1, data=bytes(8), is_extended_id=False)
        t0 = time.monotonic()
        with pytest.raises(can.CanOperationError):
            for _ in range(1_000_000):  # nobody reads b: the socket buffer fills
                a.send(msg)
        assert time.monotonic() - t0 < 10.0


def test_datagram_bus_refuses_a_stream_socket():
    s1, s2 = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    with pytest.raises(ValueError, match="SOCK_SEQPACKET"):
        DatagramCanBus(s1)
    s1.close()
    s2.close()


class _Stalls:
    """An observer that holds ticks ``at`` (counted from 1) up for ``stall_s`` (s) each, like a
    stall inside the tick; ``times`` are their loop times."""

    def __init__(self, at: tuple[int, ...], stall_s: float, stop=None) -> None:
        self.n, self.at, self.stall_s, self.stop = 0, set(at), stall_s, stop
        self.times: list[float] = []

    def offer(self, sample) -> None:
        self.n += 1
        if self.n in self.at:
            self.times.append(sample.t)
            time.sleep(self.stall_s)
        if self.stop is not None and self.n == max(self.at) + 100:
            self.stop()


def test_an_overrun_is_recorded_with_where_its_time_went():
    # Three stalls of 2.5 ms in the observers' part of the tick. What a loaded machine cannot
    # change: a stalled tick that is recorded as an overrun has at least the stall in its
    # "publish" part (load only adds time). A stalled tick the scheduler also started late is
    # a late start instead, which is not recorded; with three, at least one is an overrun
    # unless the thread started late three times in a second. That one stall costs one miss
    # is the schedule's rule, tested without a clock in test_control_parts.py.
    cfg = realtime_as_deployed(CFG)
    with build_daemon(cfg, load_profile_table(), SimulatedMotors(cfg, Treadmill(1.0), realtime=True)) as dm:
        # stopped 100 ticks after the last stall (a loaded machine skips missed deadlines: a
        # second may hold fewer than 1000 ticks); 30 s is a bound
        stalls = _Stalls(at=(300, 500, 700), stall_s=0.0025, stop=dm.loop.request_stop)
        dm.loop.observers.append(stalls)
        dm.loop.supervisor.request_assist()
        stats = dm.loop.run(30.0)
    assert len(stalls.times) == 3
    stalled = [o for o in stats.overrun_ticks if o.t in stalls.times]
    assert stalled, f"no stalled tick recorded as an overrun: {stats.overrun_ticks}"
    for o in stalled:
        assert o.publish >= 0.0024, o  # the observer's 2.5 ms, in its part

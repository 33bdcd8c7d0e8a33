"""The real-time simulated motors in their own process, reached through python-can's socketcand interface."""

import time

import can

from daemon.assembly import build_daemon
from daemon.can_ak80 import AK80Driver
from daemon.deadline_floor import measure_floor
from daemon.motors_process import SimulatedExoProcess
from daemon.run_summary import RunSummary
from daemon.settings import load_exo_config, load_profile_table
from daemon.sim_walker import Treadmill

CFG = load_exo_config()


def test_motor_process_answers_both_motors_over_socketcand():
    with SimulatedExoProcess(CFG, Treadmill(1.0)) as sim:
        bus = sim.open_bus()
        assert type(bus).__name__ == "SocketCanDaemonBus"
        ids = {"left": CFG.can.left_motor_id, "right": CFG.can.right_motor_id}
        drv = AK80Driver(bus, ids, CFG.can.limits(), CFG.can.master_id)
        drv.enter_motor_mode()
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and not all(drv.status[leg].replies >= 20 for leg in ids):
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


def test_realtime_daemon_assists_with_motors_in_a_process():
    summary = RunSummary(settle_s=1.0)
    with build_daemon(CFG, load_profile_table(), Treadmill(1.0), realtime=True, observers=[summary]) as dm:
        dm.loop.supervisor.request_assist()
        dm.loop.run(6.0)
        assert dm.driver.health.send_errors == 0
    fig = summary.figures()
    assert fig["states"].get("assist", 0) > 1000
    assert fig["rmse_true_vs_desired_nm"] < 0.5  # real time on a shared machine: loose, the simulated-time tests are strict


def test_send_to_a_dead_motor_process_is_counted_not_raised():
    sim = SimulatedExoProcess(CFG, Treadmill(1.0))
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
    assert 250 <= f["ticks"] <= 310 and 0.0 <= f["deadline_miss_pct"] <= 100.0

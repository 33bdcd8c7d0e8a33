"""The control loop on the simulated exo: real AK80-9 frames over python-can's virtual bus."""

import os
import signal
import subprocess
import time

import can
import pytest

from exo_daemon.assembly import build_daemon
from exo_daemon.control.observers import Recorder
from exo_daemon.control.run_summary import RunSummary
from exo_daemon.control.table_file import load_profile_table
from exo_daemon.motors.can_ak80 import ENTER_MOTOR_MODE, EXIT_MOTOR_MODE, unpack_mit_command
from exo_daemon.settings import load_exo_config
from exo_daemon.simulation.backend import SimulatedMotors
from exo_daemon.simulation.walker import OutdoorRoute, Treadmill
from tests.helpers import EXO

CFG = load_exo_config()
TABLE = load_profile_table()
ZERO_WITHIN_S = 0.020  # the bound the supervisor states


class At:
    """An observer that runs ``action`` once, at the first tick at or after ``t``."""

    def __init__(self, t, action):
        self.t, self.action, self.done = t, action, False

    def offer(self, s):
        if not self.done and s.t >= self.t:
            self.done = True
            self.action()


def run_with_fault(inject, t_fault=5.0, duration=5.5):
    rec = Recorder()
    with build_daemon(CFG, TABLE, SimulatedMotors(CFG, Treadmill(1.0)), observers=[rec]) as dm:
        dm.loop.observers.append(At(t_fault, lambda: inject(dm)))
        dm.loop.supervisor.request_assist()
        dm.loop.run(duration)
        motors = {leg: dm.motors.sim.motor(leg) for leg in ("left", "right")}
    return rec.samples, motors


def assert_torque_zero_within_bound(samples, t_fault):
    before = [s for s in samples if t_fault - 0.3 < s.t < t_fault]
    assert max(abs(s.legs["left"].u) + abs(s.legs["right"].u) for s in before) > 1.0  # it was assisting
    after = [s for s in samples if s.t >= t_fault + ZERO_WITHIN_S and not s.stopping]
    assert after and all(s.legs["left"].u == 0.0 and s.legs["right"].u == 0.0 for s in after)
    assert all(s.state == "fault" for s in after)


@pytest.mark.slow
def test_assists_on_treadmill_with_good_tracking():
    summary = RunSummary()
    with build_daemon(CFG, TABLE, SimulatedMotors(CFG, Treadmill(1.0)), observers=[summary]) as dm:
        dm.loop.supervisor.request_assist()
        stats = dm.loop.run(12.0)
    fig = summary.figures()
    assert fig["states"].get("assist", 0) > 10_000 and not fig["faults"]
    assert fig["rmse_true_vs_desired_nm"] < 0.2
    assert fig["rmse_estimate_vs_desired_nm"] < 0.2
    assert fig["rmse_speed_mps"] < 0.03
    assert fig["peak_command_nm"] <= CFG.actuator.peak_torque
    assert stats.ticks > 12_000
    # Both legs' gait events are flagged: one per leg per stride (cycle ~1.1 s at 1.0 m/s)
    assert 2 * 12.0 / 1.3 < fig["event_ticks"] < 2 * 12.0 / 0.9 + 2


def test_missing_replies_bring_torque_to_zero_within_bound():
    def drop(dm):
        dm.motors.sim.motor("right").drop_replies = True

    samples, _ = run_with_fault(drop)
    assert_torque_zero_within_bound(samples, 5.0)
    assert any("motor reply missing: right" in f for f in samples[-1].faults)


def test_stuck_bus_is_a_fault():
    samples, motors = run_with_fault(lambda dm: setattr(dm.motors.sim.emulator, "bus_stuck", True))
    assert_torque_zero_within_bound(samples, 5.0)
    # The motors heard nothing, so only their own command timeout (0.1 s) stopped them.
    assert abs(motors["left"].torque) < 0.01 and abs(motors["right"].torque) < 0.01
    assert any("motor reply missing: left" in f and "right" in f for f in samples[-1].faults)


def test_motor_error_is_a_fault_with_its_reason():
    def err(dm):
        dm.motors.sim.motor("left").error_code = 2

    samples, _ = run_with_fault(err)
    assert_torque_zero_within_bound(samples, 5.0)
    assert "motor error: left: over-current" in samples[-1].faults


def test_over_temperature_and_estop():
    def hot(dm):
        dm.motors.sim.motor("left").heat = 100.0

    samples, _ = run_with_fault(hot)
    assert_torque_zero_within_bound(samples, 5.0)
    assert any(f.startswith("over-temperature") for f in samples[-1].faults)

    samples, _ = run_with_fault(lambda dm: dm.loop.supervisor.estop("e-stop from test"))
    assert_torque_zero_within_bound(samples, 5.0)
    assert "e-stop from test" in samples[-1].faults


def test_fault_needs_explicit_reset_and_clear_checks():
    with build_daemon(CFG, TABLE, SimulatedMotors(CFG, Treadmill(1.0))) as dm:
        dm.loop.observers.append(At(2.0, lambda: dm.loop.supervisor.estop()))
        dm.loop.observers.append(At(2.5, lambda: dm.loop.supervisor.request_assist()))
        dm.loop.supervisor.request_assist()
        dm.loop.observers.append(At(3.0, lambda: None))
        rec = Recorder()
        dm.loop.observers.append(rec)
        dm.loop.observers.append(At(3.0, dm.loop.supervisor.reset))
        dm.loop.observers.append(At(3.2, dm.loop.supervisor.request_assist))
        dm.loop.run(3.5)
    states = {round(s.t, 3): s.state for s in rec.samples}
    assert states[2.8] == "fault"  # a request to assist does not clear a fault
    assert states[3.1] == "off"  # reset -> off
    assert states[3.4] == "assist"


@pytest.mark.slow
def test_no_command_exceeds_limits_on_route():
    rec = Recorder()
    with build_daemon(CFG, TABLE, SimulatedMotors(CFG, OutdoorRoute(40.0)), observers=[rec]) as dm:
        dm.loop.supervisor.request_assist()
        dm.loop.run(20.0)
    us = [abs(s.legs[leg].u) for s in rec.samples for leg in ("left", "right")]
    assert max(us) <= CFG.actuator.peak_torque
    speeds = {round(s.speed_true, 1) for s in rec.samples}
    assert len(speeds) >= 2  # the route changed speed


class Broken:
    def annotate(self, sample):
        raise RuntimeError("a broken annotator")


class BesidePlant:
    """Keeps each sample beside the plant's own left-strap torque (Nm) and walker speed (m/s) then."""

    def __init__(self, sim):
        self.sim, self.seen = sim, []

    def offer(self, s):
        self.seen.append((s, self.sim.motor("left").tau_int, self.sim.walker.speed))


def test_truth_comes_from_the_backends_annotator_and_a_broken_annotator_is_dropped_never_the_tick():
    with build_daemon(CFG, TABLE, SimulatedMotors(CFG, Treadmill(1.0))) as dm:
        broken = Broken()
        dm.loop.annotators.insert(0, broken)
        plant = BesidePlant(dm.motors.sim)
        dm.loop.observers.append(plant)
        dm.loop.supervisor.request_assist()
        dm.loop.run(1.0)
        assert broken not in dm.loop.annotators and len(dm.loop.annotators) == 1
    assert plant.seen and all(s.legs["left"].tau_true == tau and s.speed_true == v for s, tau, v in plant.seen)
    assert any(s.legs["left"].tau_true != 0.0 for s, _, _ in plant.seen)


def test_shutdown_sequence_as_frames_on_the_bus():
    with build_daemon(CFG, TABLE, SimulatedMotors(CFG, Treadmill(1.0))) as dm:
        sniffer = can.Bus(interface="virtual", channel=dm.motors.sim.channel, receive_own_messages=False)
        try:
            dm.loop.supervisor.request_assist()
            dm.loop.observers.append(At(4.0, dm.loop.request_stop))  # what SIGTERM does
            dm.loop.run(None)
            frames = []
            while (m := sniffer.recv(timeout=0)) is not None:
                if m.arbitration_id in (1, 2):  # commands, not replies
                    frames.append((m.timestamp, m.arbitration_id, bytes(m.data)))
        finally:
            sniffer.shutdown()
    assert [f[2] for f in frames[:2]] == [ENTER_MOTOR_MODE, ENTER_MOTOR_MODE]
    assert [f[2] for f in frames[-2:]] == [EXIT_MOTOR_MODE, EXIT_MOTOR_MODE]
    limits = CFG.can.limits()
    torques = [(mid, unpack_mit_command(d, limits)[4]) for _, mid, d in frames[2:-2]]
    # The last command to each motor before exit is zero torque (within one LSB)
    for mid in (1, 2):
        last = [t for m, t in torques if m == mid][-1]
        assert abs(last) < 36 / 4095
    # During the 0.2 s ramp (200 ticks at 1 kHz), the torque magnitude decays to zero
    tail = [abs(t) for m, t in torques if m == 1][-210:]
    assert max(tail[:20]) > 1.0 and max(tail[-15:]) < 0.08 * max(tail[:20]) + 0.1


def test_a_tick_that_raises_still_ends_with_zero_torque_and_motor_mode_exited():
    with build_daemon(CFG, TABLE, SimulatedMotors(CFG, Treadmill(1.0))) as dm:
        sniffer = can.Bus(interface="virtual", channel=dm.motors.sim.channel, receive_own_messages=False)
        try:
            dm.loop.supervisor.request_assist()

            def broken_profile(speed):
                raise RuntimeError("a bug in the profile look-up")

            # at 6 s: assistance begins after 3 recognized strides and a one-cycle ramp (exo_daemon.gait.walking)
            dm.loop.observers.append(At(6.0, lambda: setattr(dm.profile, "curve_for", broken_profile)))
            with pytest.raises(RuntimeError, match="profile look-up"):
                dm.loop.run(10.0)
            frames = []
            while (m := sniffer.recv(timeout=0)) is not None:
                if m.arbitration_id in (1, 2):
                    frames.append((m.arbitration_id, bytes(m.data)))
        finally:
            sniffer.shutdown()
    assert [d for _, d in frames[-2:]] == [EXIT_MOTOR_MODE, EXIT_MOTOR_MODE]
    last = {mid: unpack_mit_command(d, CFG.can.limits())[4] for mid, d in frames[-4:-2]}
    assert set(last) == {1, 2} and all(abs(t) < 36 / 4095 for t in last.values())
    assert max(abs(unpack_mit_command(d, CFG.can.limits())[4]) for _, d in frames[-200:-4]) > 1.0  # it was assisting


def test_sigterm_stops_the_daemon_process_cleanly():
    proc = subprocess.Popen(
        [EXO, "daemon", "sim", "--duration", "600", "--realtime"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=os.environ | {"PYTHONUNBUFFERED": "1"},
    )
    try:
        assert "simulated exo" in proc.stdout.readline()
        time.sleep(1.5)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "shutdown complete" in out


def test_bad_config_names_the_key(tmp_path):
    p = tmp_path / "exo.yaml"
    p.write_text("control:\n  kp: fast\n")
    res = subprocess.run([EXO, "daemon", "sim", "--config", str(p), "--duration", "1"], capture_output=True, text=True)
    assert res.returncode == 2
    assert "control.kp: expected a number" in res.stderr


@pytest.mark.parametrize(
    "trial, words", [("1,2,3", "a list of 6 items"), ("15,30,37,1,65,-9", "--trial refused: b1=30"), ("30,5,20,1,65,-9", "a2: knot times")]
)
def test_unsafe_trial_refused(trial, words):
    res = subprocess.run([EXO, "daemon", "sim", "--duration", "1", "--trial", trial], capture_output=True, text=True)
    assert res.returncode == 2 and words in res.stderr

"""The stride model (M qddot, NDOB velocity), stride-to-stride learning, gait re-settling, and the
control law they give on the simulated exo against the paper's literal form."""

import math

import numpy as np
import pytest

from exo_daemon.assembly import build_daemon
from exo_daemon.control.filters import LowPass
from exo_daemon.control.run_summary import RunSummary
from exo_daemon.control.table_file import load_profile_table
from exo_daemon.gait.cycle_detector import GaitDetector
from exo_daemon.gait.stride_acceleration import StrideAccelerationModel
from exo_daemon.gait.stride_learning import StrideErrorLearning
from exo_daemon.settings import ExoConfig, load_exo_config
from exo_daemon.simulation.backend import SimulatedMotors
from exo_daemon.simulation.walker import Treadmill
from exo_protocol.config_loader import build, to_dict
from tests.helpers import realtime_as_deployed

DT = 0.001

CFG = load_exo_config()


def hip(t, T):
    """A two-harmonic hip angle (rad) and its exact velocity and acceleration."""
    w = 2 * math.pi / T
    th = w * t
    q = 0.05 + 0.35 * math.cos(th) + 0.05 * math.sin(2 * th)
    qd = w * (-0.35 * math.sin(th) + 0.10 * math.cos(2 * th))
    qdd = w * w * (-0.35 * math.cos(th) - 0.20 * math.sin(2 * th))
    return q, qd, qdd


def event(part, t, complete):
    """A gait event and its fit at once (the loop fits a tick or so later, after the commands)."""
    part.stride_event(t, complete)
    part.update(t)


def test_stride_fit_waits_for_update_and_measures_the_stride_set_aside():
    T = 1.0
    m = StrideAccelerationModel(DT, 2.5, harmonics=6, lead_s=0.0)
    n = round(T / DT)
    for k in range(2 * n):
        if k % n == 0:
            event(m, k * DT, complete=k > 0)
        m.add(hip(k * DT, T)[0])
    coef = m.coef
    m.stride_event(2 * n * DT, complete=True)  # set aside, not fitted yet: the old series goes on
    assert m.pending and m.coef is coef
    for k in range(3):
        m.add(hip(2 * n * DT + k * DT, T)[0])
    m.update(2 * n * DT + 3 * DT)
    assert not m.pending and m.coef is not coef and m.period == pytest.approx(T)
    lr = StrideErrorLearning(DT, 2.5, harmonics=4, gain=0.5, delay_s=0.0)
    for stride in range(2):
        lr.stride_event(stride * T, complete=stride > 0)
        for _ in range(n):
            lr.add(0.2)
    lr.reset()  # reset between the event and the fit: nothing is learned from that stride
    lr.update(2 * T)
    assert not lr.pending and lr.value(2 * T + 0.1) == 0.0


def test_stride_model_predicts_velocity_and_acceleration_of_a_repeating_angle():
    T = 1.1
    m = StrideAccelerationModel(DT, 2.5, harmonics=6, lead_s=0.0)
    lead = StrideAccelerationModel(DT, 2.5, harmonics=6, lead_s=0.01)  # fed the same strides
    assert not m.ready and m.acceleration(0.0) == 0.0 and m.velocity(0.0) == 0.0
    n = round(T / DT)
    for k in range(3 * n):
        t = k * DT
        for model in (m, lead):
            if k % n == 0:
                event(model, t, complete=k > 0)
            model.add(hip(t, T)[0])
    assert m.ready and m.period == pytest.approx(T)
    t = 3 * n * DT + 0.123
    _, qd, qdd = hip(t, T)
    assert m.velocity(t) == pytest.approx(qd, abs=1e-3)
    assert m.acceleration(t) == pytest.approx(qdd, abs=1e-2)
    # a lead evaluates the acceleration that far ahead
    assert lead.acceleration(t) == pytest.approx(hip(t + 0.01, T)[2], abs=1e-2)


def test_a_restart_tells_when_the_stride_just_ended_began():
    from exo_daemon.gait.stride_series import StrideSamples

    s = StrideSamples(0.001, 1.5)
    assert s.restart(1.0) is None  # the first event: no stride has ended yet
    assert s.restart(2.1) == 1.0
    s.invalidate()  # a gap in the samples does not forget when the stride began
    assert s.restart(3.2) == 2.1


@pytest.mark.parametrize("n", [1024, 1103, 1187])  # a power of two and two primes (an FFT's slow case)
def test_stride_coefficients_match_the_fft_bins_at_any_length(n):
    from exo_daemon.gait.stride_series import StrideSamples

    def fitted(x):
        s = StrideSamples(0.001, 1.5)
        s.restart()
        for v in x:
            s.add(float(v))
        s.restart()
        got = s.ended_coefficients(8)
        assert s.ended_coefficients(8) is None  # once
        return np.array(got)

    k = np.arange(n)
    smooth = 0.3 + 0.2 * np.cos(2 * np.pi * 2 * k / n + 0.4) - 0.05 * np.sin(2 * np.pi * 5 * k / n)
    ref = np.fft.rfft(smooth)[:9]
    ref = np.r_[ref[0].real / n, 2.0 / n * ref[1:]]
    assert np.abs(fitted(smooth) - ref).max() < 1e-4  # resampling a smooth stride: exact to 1e-4
    noisy = smooth + 0.01 * np.random.default_rng(n).standard_normal(n)
    got = fitted(noisy)
    assert abs(got[2] - 0.2 * np.exp(0.4j)) < 3e-3 and abs(got[5] - 0.05j) < 3e-3  # the harmonics put in, through noise


def test_stride_model_forgets_an_implausible_stride_and_reports_the_velocity_jump():
    T = 1.0
    m = StrideAccelerationModel(DT, 2.5)
    n = round(T / DT)
    for k in range(2 * n):
        if k % n == 0:
            event(m, k * DT, complete=k > 0)
        m.add(hip(k * DT, T)[0])
    m.take_velocity_jump()
    event(m, 2 * n * DT, complete=True)
    assert abs(m.take_velocity_jump()) < 1e-3  # the same stride again: no jump
    t_bad = 2 * n * DT + 0.3
    v_before = m.velocity(t_bad)
    assert abs(v_before) > 0.1
    event(m, t_bad, complete=False)
    assert not m.ready and m.acceleration(2.5) == 0.0 and m.velocity(2.5) == 0.0
    assert m.take_velocity_jump() == pytest.approx(-v_before)  # the model's velocity fell to 0 here
    with pytest.raises(ValueError):
        StrideAccelerationModel(DT, 2.5, harmonics=0)


def test_stride_learning_removes_a_repeating_error_and_stays_bounded():
    T, n = 1.0, 1000
    lr = StrideErrorLearning(DT, 2.5, harmonics=8, gain=0.5, delay_s=0.0, limit_nm=1.5)
    target = [0.2 * math.sin(2 * math.pi * k / n) + 0.1 * math.cos(4 * math.pi * k / n) + 0.05 for k in range(n)]
    rms = []
    for stride in range(12):
        event(lr, stride * T, complete=stride > 0)
        errs = []
        for k in range(n):
            e = target[k] - lr.value(stride * T + k * DT)  # the correction cancels the error one for one
            lr.add(e)
            errs.append(e)
        rms.append(float(np.sqrt(np.mean(np.square(errs)))))
    assert rms[0] > 0.15 and rms[-1] < 0.01 * rms[0]
    # bounded: an error far beyond the limit is learned only up to it
    big = StrideErrorLearning(DT, 2.5, gain=1.0, limit_nm=0.5)
    for stride in range(3):
        event(big, stride * T, complete=stride > 0)
        for k in range(n):
            big.add(10.0 * math.sin(2 * math.pi * k / n))
    assert max(abs(big.value(2 * T + k * DT)) for k in range(0, n, 10)) <= 0.5 + 1e-9
    event(big, 3 * T, complete=False)
    assert big.value(3 * T + 0.1) == 0.0
    off = StrideErrorLearning(DT, 2.5, gain=0.0)
    for stride in range(3):
        event(off, stride * T, complete=stride > 0)
        for _ in range(n):
            off.add(1.0)
    assert off.value(2.5) == 0.0


def test_lowpass_shift_moves_output_by_the_offset():
    f = LowPass(8.0, 1000.0, 2)
    for _ in range(2000):
        y = f(1.0)
    f.shift(0.5)
    assert f(1.5) == pytest.approx(y + 0.5, abs=1e-9)


def test_gait_resettles_after_the_cycle_that_straddles_a_change_of_pace():
    g = GaitDetector(CFG.gait, DT)
    g.cycles.extend([0.9, 0.9, 0.9, 0.9])
    g.last_event = 0.0
    g.armed = True
    g.reference = 0.0
    # events: a straddling cycle (within the change threshold), then the new pace
    t = 0.0
    for period in (0.947, 1.1):
        t += period
        g.armed, g.reference = True, 0.0
        assert g.update(t, -0.1)
    assert g.cycle_time == pytest.approx(1.1)


def _treadmill_figures(overrides: dict, speed: float = 1.4, seconds: float = 14.0) -> dict:
    d = to_dict(CFG)
    d["control"].update(overrides)
    cfg = build(ExoConfig, d)
    summary = RunSummary(settle_s=5.0)
    with build_daemon(cfg, load_profile_table(), SimulatedMotors(cfg, Treadmill(speed)), observers=[summary]) as dm:
        dm.loop.supervisor.request_assist()
        dm.loop.run(seconds)
    return summary.figures()


@pytest.mark.slow
def test_default_law_tracks_the_true_torque_and_beats_the_literal_form():
    """At 1.4 m/s the true torque is within 0.06 Nm of the desired, and learning from the measured
    velocity's observer beats learning from the control's own estimate on the true torque and on
    the estimate's own error; the paper's 0.03 Nm (estimate vs desired) holds at 1.0 m/s."""
    ours = _treadmill_figures({})
    from_estimate = _treadmill_figures({"learning_observer": "control"})
    paper = _treadmill_figures(
        {"kp": 0.5, "kd": 0.005, "ndob_x": 0.3, "acceleration_feedforward": "encoder", "ndob_velocity": "measured", "learning_gain": 0}
    )
    assert ours["rmse_true_vs_desired_nm"] <= 0.06
    assert ours["rmse_true_vs_desired_nm"] < from_estimate["rmse_true_vs_desired_nm"] - 0.01
    assert ours["rmse_estimate_vs_true_nm"] <= from_estimate["rmse_estimate_vs_true_nm"]
    # learning from its own estimate, the law brings that estimate (not the torque) to the desired
    assert from_estimate["rmse_estimate_vs_desired_nm"] < ours["rmse_estimate_vs_desired_nm"] <= 0.05
    assert _treadmill_figures({}, speed=1.0)["rmse_estimate_vs_desired_nm"] <= 0.03
    assert paper["rmse_true_vs_desired_nm"] > 2 * ours["rmse_true_vs_desired_nm"]
    assert paper["rmse_estimate_vs_desired_nm"] > 2 * ours["rmse_estimate_vs_desired_nm"]
    assert not ours["faults"] and ours["peak_command_nm"] <= CFG.actuator.peak_torque


def test_a_precomputed_spectrum_is_the_one_update_uses_and_a_stale_one_is_not():
    from exo_daemon.gait.stride_series import StrideSamples

    s = StrideSamples(DT, 2.5)
    s.restart()
    for k in range(1000):
        s.add(hip(k * DT, 1.0)[0])
    s.restart()
    assert not s.spectrum_ready(6)
    s.precompute(6)
    assert s.spectrum_ready(6) and not s.spectrum_ready(5)  # for these harmonics only
    pre = s._spec[2]
    got = s.ended_coefficients(6)
    assert got is pre  # taken, not computed again
    # The same stride computed in the control thread gives the same numbers.
    s2 = StrideSamples(DT, 2.5)
    s2.restart()
    for k in range(1000):
        s2.add(hip(k * DT, 1.0)[0])
    s2.restart()
    assert s2.ended_coefficients(6) == pre
    # A stride set aside after the precompute is computed afresh, never served the old result.
    for k in range(900):
        s2.add(0.3 * math.sin(2 * math.pi * k / 900))
    s2.restart()
    s2.precompute(6)
    old = s2._spec[2]
    for _ in range(900):
        s2.add(0.0)
    s2.restart()  # the stride precomputed above is dropped unused
    assert not s2.spectrum_ready(6)
    fresh = s2.ended_coefficients(6)
    assert fresh is not old and abs(fresh[1]) < 1e-12 < abs(old[1])


def test_fit_worker_runs_jobs_in_order_and_survives_one_that_raises():
    from exo_daemon.gait.fit_worker import FitWorker

    seen = []
    with FitWorker() as w:
        w.submit(lambda: seen.append(1))
        w.submit(lambda: 1 / 0)
        w.submit(lambda: seen.append(2))
    assert seen == [1, 2] and w.done == 2 and w.failed == 1 and not w.alive


def loop_with_fitter(fitter):
    """A simulated-time daemon whose loop has a helper for its fits (as in real time), ticked by hand."""
    from exo_daemon.control.clock import SimClock

    dm = build_daemon(CFG, load_profile_table(), SimulatedMotors(CFG, Treadmill(1.0)))
    dm.loop.supervisor.request_assist()
    dm.loop._fitter = fitter
    clock: SimClock = dm.loop.clock
    dm.loop.start()
    return dm, clock


def tick_for(dm, clock, seconds):
    for _ in range(round(seconds / dm.loop.dt)):
        dm.loop.tick(clock.now())
        clock.sleep_until(clock.now() + dm.loop.dt)


class AtOnceHelper:
    """A helper that runs each job as it is handed over: the loop must still apply it on a later tick."""

    patience_ticks = 50

    def __init__(self):
        self.jobs = 0

    def submit(self, job):
        job()
        self.jobs += 1


def test_the_loop_hands_fits_to_the_helper_and_applies_them_on_a_later_tick():
    helper = AtOnceHelper()
    dm, clock = loop_with_fitter(helper)
    with dm:
        model = dm.loop.stride_model["left"]
        seen_pending = 0
        for _ in range(9000):  # learning begins once the walking gate's share is whole (~4 s)
            was_pending = model.pending
            dm.loop.tick(clock.now())
            clock.sleep_until(clock.now() + dm.loop.dt)
            if was_pending and model.pending:  # the tick that handed it over left it pending
                seen_pending += 1
        assert helper.jobs >= 8 and seen_pending >= 1 and model.ready
        assert min(lr.strides_learned for lr in dm.loop.learning.values()) >= 2


@pytest.mark.slow
def test_the_real_helper_thread_does_the_fits_in_real_time():
    class Peek:
        done = 0

        def offer(self, s):
            if dm.loop._fitter is not None:
                self.done = dm.loop._fitter.done
                if self.done >= 2:  # enough: a busy machine may take longer to get there, never fail
                    dm.loop.request_stop()

    peek = Peek()
    cfg = realtime_as_deployed(CFG)
    with build_daemon(cfg, load_profile_table(), SimulatedMotors(cfg, Treadmill(1.0), realtime=True), observers=[peek]) as dm:
        dm.loop.supervisor.request_assist()
        dm.loop.run(30.0)
        assert dm.loop._fitter is None  # closed with the run
    assert peek.done >= 2  # the helper did fits (one per leg's second stride at least)


def test_a_helper_that_never_delivers_only_delays_the_fit():
    from exo_daemon.gait.fit_worker import FitWorker

    dead = FitWorker()
    dead.close()  # its thread has ended: what is submitted is never run
    dm, clock = loop_with_fitter(dead)
    with dm:
        tick_for(dm, clock, 9.0)  # learning begins once the walking gate's share is whole (~4 s)
        assert all(m.ready for m in dm.loop.stride_model.values())  # fitted in the loop's own ticks, after the patience
        assert min(lr.strides_learned for lr in dm.loop.learning.values()) >= 2

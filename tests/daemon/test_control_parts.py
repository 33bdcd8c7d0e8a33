import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exo_daemon.control.filters import LowPass
from exo_daemon.control.ndob import NDOB
from exo_daemon.control.profile_limits import ProfileLimits
from exo_daemon.control.profile_table import ProfileTable
from exo_daemon.control.table_file import load_profile_table
from exo_daemon.control.torque_limiter import TorqueLimiter
from exo_daemon.gait.cycle_detector import GaitDetector, cycle_from_speed, fit_speed_model, speed_from_cycle
from exo_daemon.settings import GaitSettings
from exo_protocol import wire
from exo_protocol.profile import Profile, TableRow
from exo_protocol.profile_curve import PhaseCurve, knots, torque_at_phase
from exo_protocol.safe_bounds import SafeBounds

M, G = 1.56e-2, 0.879


@pytest.mark.parametrize("rate", [100, 500, 1000, 2000])
def test_ndob_converges_on_constant_disturbance(rate):
    dt = 1.0 / rate
    sub = max(1, int(round(20000 / rate)))
    h = dt / sub
    obs = NDOB(M, 0.3, dt)
    q, qd, dist = 0.1, 0.0, 2.0
    est = []
    u = q_term = 0.0
    for k in range(int(1.0 * rate)):
        t = k * dt
        est.append(obs.update(u, q_term, qd))
        q_term = G * math.sin(q)
        u = dist + q_term - 2.0 * q - 0.2 * qd + 0.5 * math.sin(3 * t)  # held over the step (ZOH)
        for _ in range(sub):  # M qddot = u - G(q) - tau_dist
            qdd = (u - G * math.sin(q) - dist) / M
            qd += qdd * h
            q += qd * h
    assert abs(est[-1] - dist) < 0.05, est[-1]
    assert all(np.isfinite(est))
    # stable even where forward Euler (L dt > 2) is not
    assert obs.a > 0 and obs.a < 1


def test_ndob_rejects_bad_parameters():
    with pytest.raises(ValueError):
        NDOB(0.0, 0.3, 0.001)


def _synthetic_gait(T, seconds, dt=0.001, amp=0.35, noise=0.002, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(0, seconds, dt)
    th = 2 * np.pi * t / T
    return t, 0.05 + amp * np.cos(th) + 0.15 * amp * np.sin(2 * th) + noise * rng.standard_normal(len(t))


@pytest.mark.parametrize("T", [0.9, 1.1, 1.45])
def test_gait_detector_cycle_phase_and_speed(T):
    gs = GaitSettings()
    det = GaitDetector(gs, 0.001)
    t, q = _synthetic_gait(T, 12.0)
    for ti, qi in zip(t, q):
        det.update(ti, qi)
    assert det.n_cycles >= 6
    assert det.cycle_time == pytest.approx(T, abs=0.003)
    # True phase: 0 % at the cosine's maximum (heel strike); the detector's event is 25 %.
    tn = t[-1]
    true_phase = (100 * tn / T) % 100
    err = (det.phase(tn) - true_phase + 50) % 100 - 50
    assert abs(err) < 2.0
    assert det.speed() == pytest.approx(speed_from_cycle(T, 7.2, 0.2, -2.0), abs=0.01)


def test_gait_detector_ignores_noise_and_standing():
    det = GaitDetector(GaitSettings(), 0.001)
    rng = np.random.default_rng(1)
    for k in range(5000):  # standing with sensor noise: no cycles
        det.update(k * 0.001, 0.05 + 0.01 * rng.standard_normal())
    assert det.n_cycles == 0 and det.phase(5.0) is None and det.speed() is None


def test_speed_model_inverse_and_fit():
    for v in (0.6, 1.0, 1.4):
        assert speed_from_cycle(cycle_from_speed(v, 7.2, 0.2, -2), 7.2, 0.2, -2) == pytest.approx(v)
    rng = np.random.default_rng(0)
    T = rng.uniform(0.85, 1.5, 60)
    v = 6.0 * np.exp(-1.8 * T) + 0.25 + 0.005 * rng.standard_normal(60)
    a, b, k = fit_speed_model(T, v)
    assert a == pytest.approx(6.0, rel=0.2) and b == pytest.approx(0.25, abs=0.08) and k == pytest.approx(-1.8, rel=0.15)
    with pytest.raises(ValueError):
        fit_speed_model([1.0, 2.0], [1.0, 0.5])
    with pytest.raises(ValueError, match="asymptote"):
        cycle_from_speed(0.1, 7.2, 0.2, -2)


def test_profile_table_interpolates_and_clamps():
    table = load_profile_table()

    def at(v: float) -> np.ndarray:
        return np.asarray(table.params_at(v))

    np.testing.assert_allclose(at(0.8), (at(0.6) + at(1.0)) / 2)
    np.testing.assert_allclose(at(0.1), at(0.6))
    np.testing.assert_allclose(at(3.0), at(1.4))
    limits = ProfileLimits(SafeBounds())
    t2 = ProfileTable([TableRow(0.6, table.params_at(0.6)), TableRow(1.0, Profile(12, 4, 35, 1, 60, -8))], limits)
    assert t2.params_at(1.0) == Profile(12, 4, 35, 1, 60, -8) and [r.speed_mps for r in t2.rows] == [0.6, 1.0]
    with pytest.raises(wire.Refused, match="b1=40 Nm outside") as out:
        ProfileTable([TableRow(1.0, [12, 40, 35, 1, 60, -8])], limits)
    assert out.value.code is wire.Code.OUT_OF_BOUNDS
    with pytest.raises(wire.Refused, match="distinct") as dup:
        ProfileTable([TableRow(1.0, [12, 4, 35, 1, 60, -8]), TableRow(1.0, [12, 4, 35, 1, 60, -8])], limits)
    assert dup.value.code is wire.Code.BAD_REQUEST
    wide = SafeBounds.from_array([[3, 25], [0, 20], [26, 48], [-3, 5], [50, 85], [-15, -4]])
    with pytest.raises(wire.Refused, match="b1=15 Nm beyond the daemon's torque limit 12 Nm"):
        ProfileTable([TableRow(1.0, [12, 15, 35, 1, 60, -8])], ProfileLimits(wide, 12.0))


def test_lowpass_passes_dc_and_attenuates():
    f = LowPass(10, 1000, 2)
    y = [f(1.0) for _ in range(100)]
    assert y[-1] == pytest.approx(1.0)
    g = LowPass(10, 1000, 2)
    out = [g(math.sin(2 * math.pi * 200 * k / 1000)) for k in range(2000)]
    assert max(abs(v) for v in out[1000:]) < 0.01
    with pytest.raises(ValueError):
        LowPass(600, 1000)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-40, 40)), min_size=1, max_size=400))
def test_limiter_never_exceeds_its_bounds(requests):
    dt = 0.001
    lim = TorqueLimiter(9.0, 15.0, 2.0, 600.0, 2000.0, dt)
    prev = 0.0
    for r in requests:
        bound = lim.bound
        u = lim(r)
        assert math.isfinite(u)
        assert abs(u) <= bound + 1e-12
        assert abs(u) - abs(prev) <= 600.0 * dt + 1e-9  # growth of |u| is rate-limited
        assert abs(u - prev) <= 2000.0 * dt + 1e-9
        prev = u


def test_limiter_thermal_budget_falls_back_to_continuous():
    lim = TorqueLimiter(9.0, 15.0, 1.0, 1e6, 1e6, 0.001)
    outs = [lim(20.0) for _ in range(3000)]
    assert max(outs) == pytest.approx(15.0)
    assert outs[-1] == pytest.approx(9.0)  # budget spent: continuous only
    # Cooling: below continuous for a while restores the peak
    for _ in range(5000):
        lim(0.0)
    assert lim.bound == 15.0


def test_the_active_curve_follows_the_speed_in_steps_of_a_hundredth():
    from exo_daemon.control.active_profile import ActiveProfile

    table = load_profile_table()
    prof = ActiveProfile(table)
    phases = np.linspace(-50.0, 150.0, 401)
    for v in (0.6, 0.83, 1.4, 2.0):
        curve = prof.curve_for(v)
        np.testing.assert_allclose([curve(p) for p in phases], torque_at_phase(table.params_at(v), phases), atol=1e-12)
    assert prof.curve_for(1.404) is prof.curve_for(1.396)  # both round to 1.40: the same curve, not rebuilt
    assert prof.curve_for(1.39) is not prof.curve_for(1.40)
    prof.replace_table(ProfileTable([*table.rows[:-1], TableRow(1.4, [12, 4, 35, 1, 60, -8])], table.limits))
    assert prof.curve_for(1.40).params == Profile(12.0, 4.0, 35.0, 1.0, 60.0, -8.0)  # a new table is never served from the old cache
    prof.set_off()
    assert prof.curve_for(1.0) is None


def test_phase_curve_equals_the_vectorized_profile_and_knots_refuse_what_a_profile_refuses():
    rng = np.random.default_rng(3)
    for _ in range(100):
        a, b = np.sort(rng.uniform(1.0, 99.0, 3)), rng.uniform(-12.0, 12.0, 3)
        x = [a[0], b[0], a[1], b[1], a[2], b[2]]
        ph = np.concatenate([rng.uniform(-200.0, 300.0, 300), a, [0.0, 100.0, 99.999]])
        curve = PhaseCurve(Profile.of(x))
        np.testing.assert_allclose([curve(p) for p in ph], torque_at_phase(x, ph), atol=1e-12)
    refused = [([30, 1, 20, 1, 60, -1], "strictly increasing"), ([20, 1, 30, 1, 60], "6 items"), ([20, np.nan, 30, 1, 60, -1], "finite")]
    for bad, why in refused:
        with pytest.raises(ValueError, match=why):
            Profile.of(bad)
        with pytest.raises(ValueError, match=why):
            knots(bad)


def test_table_params_at_interpolates_in_plain_floats():
    table = load_profile_table()
    for v in (-1.0, 0.6, 0.7, 0.99, 1.0, 1.23, 1.4, 5.0, float("nan"), float("inf")):
        got = table.params_at(v)
        assert isinstance(got, Profile) and all(type(p) is float for p in got)
        speeds, params = [r.speed_mps for r in table.rows], np.array([list(r.params) for r in table.rows])
        want = params[0] if not np.isfinite(v) else [np.interp(v, speeds, params[:, j]) for j in range(6)]
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_deadline_schedule_tells_a_late_start_from_an_overrun():
    from exo_daemon.control.clock import DeadlineSchedule

    s = DeadlineSchedule(0.001, 0.0)
    assert not s.tick_done(0.0004, started=0.0)  # on time
    assert s.tick_done(0.0028, started=0.001)  # began when due, ended 0.8 ms after its deadline: overran
    # The deadline at 2 ms is past: the next tick waits for 3 ms and has a whole period, so
    # one stall is one miss (it is not started at once in a slot that is mostly gone).
    assert s.next_t == pytest.approx(0.003)
    assert not s.tick_done(0.0033, started=0.003)
    assert s.tick_done(0.0052, started=0.0046)  # began 0.6 ms after it was due: a late start
    assert s.next_t == pytest.approx(0.006)
    assert (s.misses, s.late_starts, s.overruns) == (2, 1, 1)
    assert s.max_late_s == pytest.approx(0.0006)
    assert not s.tick_done(0.00605, started=0.006)  # due at 6 ms, done within its period
    assert s.tick_done(0.02) and s.late_starts == 1  # no start given: a miss, not classified
    assert s.next_t == pytest.approx(0.021)  # the first deadline after the end, never one already past


def test_a_long_fault_keeps_one_entry_per_kind_with_its_count_and_latest_text():
    from exo_daemon.control.safety import MAX_FAULTS, SafetyContext, Supervisor, bus_errors, joint_range

    sup = Supervisor(
        [("joint_range", joint_range(1.6)), ("bus_errors", bus_errors()), ("flaky", lambda ctx: f"check {int(ctx.now) % 50}: failing")]
    )
    for i in range(2000):
        sends = i % 40  # the send errors in a row climb to 39, then the bus recovers for 3 ticks
        sup.evaluate(SafetyContext(float(i), 0.0, {}, {}, {}, {"left": 2.0 + i / 1000, "right": 0.0}, consecutive_send_errors=sends))
    assert len(sup.faults) == 3 <= MAX_FAULTS, sup.faults
    angle, flaky, sends = sup.faults
    assert angle == "joint angle beyond +-1.6 rad: left 4.00 rad", angle  # the latest value, began once
    assert sends == "CAN send failing (39 in a row): bus-off or interface down (50 times)", sends
    assert flaky.startswith("check 49: failing")
    assert sup.fault_kinds == ("joint_range", "flaky", "bus_errors")


def test_a_switch_of_the_ndobs_velocity_source_is_not_read_as_an_acceleration():
    from exo_daemon.control.ndob import NDOB

    def run(rebase: bool) -> float:
        obs = NDOB(inertia=0.0156, x_gain=0.07, dt=0.001)
        for _ in range(200):
            obs.update(2.0, 0.0, 1.0)  # steady: 2 Nm applied, nothing else
        if rebase:
            obs.rebase(-0.5)  # the stride model's velocity goes; the motor's reads 1.5 rad/s less
        return obs.update(2.0, 0.0, -0.5)

    assert run(rebase=True) == pytest.approx(2.0, abs=1e-6)
    assert run(rebase=False) > 15.0  # read as 1,500 rad/s^2 of acceleration: a 20 Nm spike


def test_a_fault_ends_the_applied_trial_and_its_answer_says_so_with_the_exos_state():
    from exo_daemon.control.observers import TickSample
    from exo_daemon.network.trials import TrialTracker

    def tick(t: float, state: str, cycles: int, faults: tuple[str, ...] = ()) -> tuple[TickSample, int]:
        return TickSample(t=t, state=state, phase=None, cycle_time=None, speed=None, legs={}, faults=faults, profile_mode="trial"), cycles

    tracker = TrialTracker()
    tracker.on_tick(*tick(0.0, "assist", 0))
    trial = tracker.start()
    tracker.on_tick(*tick(1.0, "assist", 1))
    assert tracker.progress(trial).strides == 1 and tracker.progress(trial).applied
    tracker.on_tick(*tick(1.1, "fault", 1, ("e-stop: strap slipped",)))
    p = tracker.progress(trial)
    assert not p.applied and p.ended_by == "fault" and "strap slipped" in p.why and p.state == "fault"
    tracker.on_tick(*tick(1.2, "off", 2))  # reset: the ended trial counts no more strides, its answer says "off"
    p = tracker.progress(trial)
    assert p.strides == 1 and p.state == "off" and tracker.current == ("", 0)

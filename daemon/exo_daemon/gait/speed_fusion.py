"""Walking speed from the whole stride, fused over strides (``gait.speed_estimator: fused``).

Each leg's :class:`~exo_daemon.gait.stride_kinematics.StrideKinematics` gives the features of
the cycle ending at each crossing of its reference angle: two per cycle per leg, so four per
stride, each half a cycle (a quarter stride) fresher than the cycle the gait event ends.
Each becomes one observation of the speed (m/s), :func:`observed_speed`:

``v_flat = w0 + wT (A exp(K T) + B) + wR range + wP peak_flexion_velocity``

(the paper's model on the cycle time, with the thigh's range and swing velocity: a longer
stride at the same cadence swings the thigh further and faster). The weights come from the
wearer's treadmill recording (:func:`exo_daemon.gait.speed_calibration.fit_fusion`); with
``wT = 1`` and the others 0 it is the paper's model on a cycle that ends every quarter stride.

A slope: the wearer takes shorter strides at much the same cadence, so ``v_flat`` reads
fast uphill and (cadence) fast or (range) slow downhill. The cycle's mean hip angle shows
the grade: the hip is more flexed uphill, less downhill, by ``slope_mean_rad_per_grade``
(rad per unit grade, rise / run) from the wearer's flat-ground mean ``hip_flat_mean_rad``.
:func:`observed_speed` divides ``v_flat`` by ``1 + slope_speed_up g`` uphill (``g > 0``) or
``1 + slope_speed_down |g|`` downhill, the wearer's own over-reading per unit grade. All
four come from treadmill recordings at known grades (``exo daemon calibrate --record
--grade G``); ``slope_correction: false`` leaves ``v_flat`` as it is.

:class:`FusedSpeed` fuses the observations with a Kalman filter whose state is the speed
and its rate (m/s, m/s^2). Between observations the rate may change by white jerk of
spectral density ``speed_accel_mps2^2 / s`` (a wearer's speed changes by at most a few
tenths of a m/s per second), each observation has the standard deviation
``speed_obs_sd_mps``. An observation whose cycle the walking gate calls irregular (a curb,
a stumble: see :meth:`exo_daemon.gait.walking.WalkingGate.irregular`) or that lies more
than ``GATE_SD`` standard deviations from the prediction is not used. The output is the
filter's speed at the last observation plus its rate times the time since (at most one
cycle ahead), so it moves within the stride, not only at events. At a stop the filter
forgets; the first observations of a walk start it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from exo_daemon.gait.cycle_detector import speed_from_cycle
from exo_daemon.gait.slope import grade_from_mean, slope_corrected
from exo_daemon.gait.stride_kinematics import StrideFeatures, StrideKinematics, of_a_stride

if TYPE_CHECKING:
    from exo_daemon.settings import GaitSettings

LEGS = ("left", "right")
GATE_SD = 4.0  # an observation this many standard deviations from the prediction is an outlier
MIN_SPEED = 0.1  # m/s, the estimate's floor while walking
AHEAD_CYCLES = 1.0  # the estimate runs on at the filter's rate at most this share of a cycle past an observation


def flat_speed(f: StrideFeatures, g: GaitSettings) -> float:
    """``v_flat`` (m/s) of one cycle's features: the fused model without the slope's correction."""
    v_t = speed_from_cycle(f.period_s, g.speed_a, g.speed_b, g.speed_k)
    return (
        g.fusion_bias_mps
        + g.fusion_cadence * v_t
        + g.fusion_range_mps_rad * f.range_rad
        + g.fusion_swing_m_rad * f.peak_flexion_velocity_rad_s
    )


def observed_speed(f: StrideFeatures, g: GaitSettings) -> float:
    """One observation of the speed (m/s) from one cycle's features (see the module's docstring)."""
    v = flat_speed(f, g)
    if g.slope_correction:
        grade = grade_from_mean(f.mean_rad, g.hip_flat_mean_rad, g.slope_mean_rad_per_grade)
        v = slope_corrected(v, grade, g.slope_speed_up, g.slope_speed_down)
    return v


def consistent(f: StrideFeatures, g: GaitSettings) -> bool:
    """Do the cycle's cadence and hip range tell the same speed (within ``fusion_consistency_mps``)?

    In a change of pace, a start or a stop both move together (a slower stride is longer and
    narrower); a curb or a stumble makes one stride longer or shorter with an excursion of
    the swing leg, so the cadence's speed and the range's (``range = r0 + r1 v``, the wearer's
    from the calibration) part ways."""
    if g.fusion_consistency_mps <= 0 or g.range_per_mps_rad <= 0:
        return True
    v_t = speed_from_cycle(f.period_s, g.speed_a, g.speed_b, g.speed_k)
    v_r = (f.range_rad - g.range_at_rest_rad) / g.range_per_mps_rad
    return abs(v_t - v_r) <= g.fusion_consistency_mps


class FusedSpeed:
    """Speed (m/s) from both legs' cycle features, fused by a Kalman filter on speed and its rate."""

    def __init__(self, settings: GaitSettings) -> None:
        self.s = settings
        self.kin = {leg: StrideKinematics(settings.hysteresis_rad, settings.max_cycle_s) for leg in LEGS}
        self.v = 0.0  # m/s, at the last observation
        self.a = 0.0  # m/s^2
        self.p = (0.0, 0.0, 0.0)  # covariance (vv, va, aa)
        self.t = 0.0  # s, the last observation
        self.started = False
        self.cycle_time: float | None = None  # s, the last cycle's (either leg)
        self.last: StrideFeatures | None = None
        self.grade = 0.0  # the last cycle's grade (rise / run)
        self.rejected = 0  # observations beyond the innovation gate
        self.inconsistent = 0  # cycles whose cadence and range disagree

    def forget(self) -> None:
        """The wearer stopped: the next walk starts afresh."""
        self.started = False
        self.cycle_time = None
        for k in self.kin.values():
            k.forget()

    def angle(self, leg: str, t: float, q: float, qd: float, reference: float | None, irregular: bool) -> bool:
        """One tick of ``leg``: angle (rad), velocity (rad/s), the detector's reference (rad),
        whether the gate calls that leg's last cycle irregular. True if the estimate took an observation."""
        if reference is None:
            return False
        f = self.kin[leg].update(t, q, qd, reference)
        if f is None:
            return False
        s = self.s
        if not of_a_stride(f, s):
            return False
        self.cycle_time, self.last = f.period_s, f
        if irregular:
            return False
        if not consistent(f, s):
            self.inconsistent += 1
            self.hold(t)
            return False
        self.grade = grade_from_mean(f.mean_rad, s.hip_flat_mean_rad, s.slope_mean_rad_per_grade)
        return self.observe(t, observed_speed(f, s))

    def hold(self, t: float) -> None:
        """A cycle that cannot be trusted (a curb, a stumble): the estimate holds where it is
        now and stops running on at the filter's rate until an observation is taken."""
        if self.started and self.a != 0.0:
            ahead = min(max(t - self.t, 0.0), AHEAD_CYCLES * (self.cycle_time or 0.0))
            self.v, self.a, self.t = self.v + self.a * ahead, 0.0, t

    def observe(self, t: float, z: float) -> bool:
        """Fuse one observation ``z`` (m/s) at ``t`` (s); False if it was an outlier."""
        r = self.s.speed_obs_sd_mps**2
        if not self.started:
            self.v, self.a, self.p, self.t, self.started = z, 0.0, (r, 0.0, (self.s.speed_accel_mps2) ** 2), t, True
            return True
        dt = max(t - self.t, 0.0)
        q = self.s.speed_accel_mps2**2  # (m/s^2)^2 / s: white jerk
        pvv, pva, paa = self.p
        # Predict: constant rate, white jerk (the discretized Wiener-process acceleration model).
        v = self.v + self.a * dt
        pvv, pva, paa = (
            pvv + 2 * dt * pva + dt * dt * paa + q * dt**3 / 3,
            pva + dt * paa + q * dt * dt / 2,
            paa + q * dt,
        )
        s_ = pvv + r
        innov = z - v
        if innov * innov > GATE_SD * GATE_SD * s_:
            self.rejected += 1
            self.v, self.p, self.t = v, (pvv, pva, paa), t
            return False
        kv, ka = pvv / s_, pva / s_
        self.v = v + kv * innov
        self.a += ka * innov
        self.p = (pvv - kv * pvv, pva - kv * pva, paa - ka * pva)
        self.t = t
        return True

    def speed(self, now: float) -> tuple[float | None, float | None]:
        """(speed m/s, cycle time s) at ``now`` (s); (None, None) before the first observation of a walk."""
        if not self.started:
            return None, None
        ahead = min(max(now - self.t, 0.0), AHEAD_CYCLES * (self.cycle_time or 0.0))
        return max(self.v + self.a * ahead, MIN_SPEED), self.cycle_time

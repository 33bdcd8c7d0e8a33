"""The grade a wearer walks on, from the mean hip angle of the last strides.

Up a slope the hip is more flexed over the whole cycle, down a slope less: a cycle's mean
hip angle (rad, flexion +) rises by ``slope_mean_rad_per_grade`` per unit grade (rise / run,
+ uphill) from the wearer's flat-ground mean ``hip_flat_mean_rad``
(:func:`grade_from_mean`). On a slope the wearer also takes shorter strides at much the same
cadence, so a speed model fitted on flat ground reads fast there; :func:`slope_corrected`
takes the over-reading out:

``v = v_flat / (1 + c |g|)``, ``c = up`` for ``g > 0``, ``down`` for ``g < 0``,

``up`` and ``down`` the model's fractional over-reading per unit grade, fitted on treadmill
recordings at known grades (``exo daemon calibrate --record --grade G``, then ``exo daemon
calibrate rows.csv``). A grade beyond +/- 0.25 is read as 0.25, and the divisor stays within
[1/1.5, 1.5], so a mean angle far off (a strap that slipped, a wearer leaning on a rail)
changes the speed by at most half.

:class:`HipSlope` keeps the grade for the paper's cadence model and the stride estimator
(``gait.slope_correction``): the median of the mean hip angle over the cycles that ended in
the last ``slope_strides`` strides (each leg's cycle ends at both crossings of its
reference, so four cycles per stride), irregular cycles (a curb, a stumble) left out. The
fused estimator (:mod:`exo_daemon.gait.speed_fusion`) corrects each cycle's observation
instead and lets its filter average them.

The mean hip angle also moves with the assistance (the strap deflects by the torque), so the
flat-ground mean must be recorded with the profile the wearer walks with.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from typing import TYPE_CHECKING

from exo_daemon.gait.stride_kinematics import StrideKinematics, of_a_stride

if TYPE_CHECKING:
    from exo_daemon.settings import GaitSettings

LEGS = ("left", "right")
CYCLES_PER_STRIDE = 4  # both legs' cycles end at both crossings of their references
MAX_GRADE = 0.25  # rise / run: steeper than any street a wearer walks; a mean angle further off is read as this
MAX_FACTOR = 1.5  # the correction changes the flat model's speed by at most this factor either way


def grade_from_mean(mean_rad: float, flat_mean_rad: float, rad_per_grade: float) -> float:
    """The grade (rise / run, + uphill) that a mean hip angle ``mean_rad`` (rad) implies,
    within +/- :data:`MAX_GRADE`; 0 when ``rad_per_grade`` is 0 (slopes not seen) or the angle
    is not a number."""
    if not rad_per_grade or not math.isfinite(mean_rad):
        return 0.0
    return min(max((mean_rad - flat_mean_rad) / rad_per_grade, -MAX_GRADE), MAX_GRADE)


def slope_corrected(v_flat: float, grade: float, up: float, down: float) -> float:
    """The speed (m/s) a flat-ground model's ``v_flat`` (m/s) means on ``grade`` (rise / run):
    ``v_flat / (1 + c |grade|)``, ``c`` = ``up`` uphill, ``down`` downhill (per unit grade),
    the divisor kept within ``[1 / MAX_FACTOR, MAX_FACTOR]``; ``v_flat`` as it is if the
    divisor is not a number."""
    factor = 1.0 + (up if grade > 0 else down) * abs(grade)
    if not math.isfinite(factor):
        return v_flat
    return v_flat / min(max(factor, 1.0 / MAX_FACTOR), MAX_FACTOR)


class HipSlope:
    """The grade (rise / run) of the last ``slope_strides`` strides, from both legs' hip angles."""

    def __init__(self, settings: GaitSettings) -> None:
        self.s = settings
        self.kin = {leg: StrideKinematics(settings.hysteresis_rad, settings.max_cycle_s) for leg in LEGS}
        self.means: deque[float] = deque(maxlen=max(1, settings.slope_strides * CYCLES_PER_STRIDE))  # rad
        self.grade = 0.0  # rise / run, + uphill: the median mean angle's, 0 before the first cycle of a walk

    def forget(self) -> None:
        """The wearer stopped: the next walk's grade starts afresh."""
        self.means.clear()
        self.grade = 0.0
        for k in self.kin.values():
            k.forget()

    def angle(self, leg: str, t: float, q: float, qd: float, reference: float | None, irregular: bool) -> None:
        """One tick of ``leg``: angle (rad), velocity (rad/s), the detector's reference (rad),
        whether the walking gate calls that leg's last cycle irregular."""
        if reference is None:
            return
        f = self.kin[leg].update(t, q, qd, reference)
        s = self.s
        if f is None or irregular or not of_a_stride(f, s):
            return
        self.means.append(f.mean_rad)
        self.grade = grade_from_mean(statistics.median(self.means), s.hip_flat_mean_rad, s.slope_mean_rad_per_grade)

    def corrected(self, v_flat: float) -> float:
        """The paper's (or the stride estimator's) speed ``v_flat`` (m/s) on the grade walked now."""
        s = self.s
        return slope_corrected(v_flat, self.grade, s.slope_cadence_up, s.slope_cadence_down)

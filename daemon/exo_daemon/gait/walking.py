"""Is the wearer walking? The assistance's share from the gait events, and a gait phase without jumps.

:class:`WalkingGate` decides, from the two legs' gait events and hip angles alone, when
assistance may be given, and returns its share ``scale`` in [0, 1] (the loop multiplies the
whole command by it):

* a **recognized stride** is a leg's cycle (between two of its gait events) whose period
  lies in ``[min_cycle_s, max_cycle_s]``, whose hip range (max - min of the angle over the
  cycle) is at least ``min_stride_range_rad``, and during which the other leg had a gait
  event too (the legs alternate). Standing, weight shifting, small hip movements and
  sitting down or standing up fail one of these;
* from standing, assistance starts only after ``resume_strides`` recognized strides in a
  row (both legs counted), then ramps in linearly over ``resume_ramp_cycles`` cycle times;
* once walking, no gait event of either leg for ``stop_after_cycles`` times the last cycle
  time (at most ``stop_bound_s - stop_fade_s``) is a stop: the share falls linearly to
  zero over ``stop_fade_s``. So the command is zero at most
  ``min(stop_after_cycles T, stop_bound_s - stop_fade_s) + stop_fade_s`` (<= ``stop_bound_s``,
  1 s by default) after the wearer's last gait event, ``T`` the last cycle time; the
  wearer's stop (the end of the last stride) comes after that event, so it is also the
  bound from the stop. Sooner, both hips still (``|qdot| < still_velocity_rad_s``) for
  ``still_s`` is a stop too: in walking the hips turn together at most briefly (about
  50 ms at 1 m/s, 0.23 s at 0.3 m/s). A gait event during the fade (a long stride, not a
  stop) brings the share back up at the ramp-in rate.

A stride is **irregular** (:meth:`WalkingGate.irregular`) when its period differs from the
median of the same leg's last ``REFERENCE_CYCLES`` plausible periods by more than
``irregular_stride_pct``: curbs, stumbles, the strides of a start or a stop (a median, as
both legs' cycles and two cycles of a leg overlap one irregular stride). The loop keeps such a stride out of the stride models and the
learning, which would otherwise replay it as if the next stride were the same.

:class:`PhaseSmoother` removes the jump of the gait phase at an event: the phase is
extrapolated from the last cycle time between events, so after a stride shorter than the
last it jumps forward at the event (and holds just short of the event after a longer one).
The smoother carries the phase on from where it was and takes the difference out over
``phase_correction_cycles`` of a cycle, so the desired torque has no step. Angles in rad,
times in s, phase in % of the gait cycle.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from exo_daemon.settings import GaitSettings

LEGS = ("left", "right")
REFERENCE_CYCLES = 5  # a leg's recent plausible periods whose median an irregular stride is judged against


class WalkingGate:
    """Walking recognized from both legs' gait events; :meth:`update` gives the share of assistance."""

    def __init__(self, settings: GaitSettings, dt: float) -> None:
        self.s = settings
        self.dt = dt
        self.state = "standing"  # standing / starting / walking / stopping
        self.scale = 0.0
        self.recognized = 0  # recognized strides in a row since standing
        self._last_event: dict[str, float | None] = {leg: None for leg in LEGS}
        self._periods: dict[str, deque[float]] = {leg: deque(maxlen=REFERENCE_CYCLES) for leg in LEGS}  # s, plausible ones
        self._irregular: dict[str, bool] = {leg: False for leg in LEGS}
        self._other_seen = {leg: False for leg in LEGS}  # the other leg had an event since this one's last
        self._lo = {leg: math.inf for leg in LEGS}
        self._hi = {leg: -math.inf for leg in LEGS}
        self.cycle_time: float | None = None  # s, the last recognized cycle (either leg)
        self.stopped_at: float | None = None  # s, when the share last reached zero after walking
        self.just_stopped = False  # True on the tick the share reached zero after walking
        self._moving_at = 0.0  # s, when a hip last moved faster than still_velocity_rad_s
        self._still_now = {leg: False for leg in LEGS}

    @property
    def enabled(self) -> bool:
        return self.s.walking_gate

    def angle(self, leg: str, q: float, qd: float = 0.0) -> None:
        """One tick's hip angle (rad) and velocity (rad/s) of ``leg``: its range over the
        current cycle, and whether it is still."""
        self._still_now[leg] = abs(qd) < self.s.still_velocity_rad_s
        if q < self._lo[leg]:
            self._lo[leg] = q
        if q > self._hi[leg]:
            self._hi[leg] = q

    def event(self, leg: str, t: float) -> bool:
        """A gait event of ``leg`` at ``t`` (s); True if it ended a recognized stride."""
        s = self.s
        prev = self._last_event[leg]
        period = None if prev is None else t - prev
        rng = self._hi[leg] - self._lo[leg]
        plausible = period is not None and s.min_cycle_s <= period <= s.max_cycle_s
        ok = plausible and rng >= s.min_stride_range_rad and self._other_seen[leg]
        recent = self._periods[leg]
        ref = statistics.median(recent) if recent else None
        self._irregular[leg] = bool(
            period is None or not plausible or ref is None or abs(period - ref) > s.irregular_stride_pct / 100.0 * ref
        )
        if plausible:
            assert period is not None
            recent.append(period)
        else:
            recent.clear()
        other = "right" if leg == "left" else "left"
        self._other_seen[other] = True
        self._other_seen[leg] = False
        self._last_event[leg] = t
        self._lo[leg], self._hi[leg] = math.inf, -math.inf
        if ok:
            assert period is not None
            self.recognized += 1
            self.cycle_time = period
            if self.state in ("standing",) and self.recognized >= s.resume_strides:
                self.state = "starting"
            elif self.state == "stopping":
                self.state = "starting"  # a long stride, not a stop: back up at the ramp-in rate
        elif self.state == "standing":
            self.recognized = 0
        return ok

    def irregular(self, leg: str) -> bool:
        """The cycle that ``leg``'s last event ended was irregular (or not a plausible cycle)."""
        return self._irregular[leg]

    def stop_detect_s(self) -> float:
        """How long without a gait event (s) counts as a stop now."""
        s = self.s
        ct = self.cycle_time if self.cycle_time is not None else s.max_cycle_s
        return min(s.stop_after_cycles * ct, s.stop_bound_s - s.stop_fade_s)

    def update(self, now: float) -> float:
        """The share of assistance (0-1) at ``now`` (s), once per tick after the events."""
        self.just_stopped = False
        if not self.s.walking_gate:
            self.scale = 1.0
            return 1.0
        s = self.s
        events = [t for t in self._last_event.values() if t is not None]
        silent = now - max(events) if events else math.inf
        if not (self._still_now["left"] and self._still_now["right"]):
            self._moving_at = now
        still = now - self._moving_at >= s.still_s
        if self.state in ("starting", "walking") and (silent > self.stop_detect_s() or still):
            self.state = "stopping"
        if self.state == "starting":
            ct = self.cycle_time or 1.0
            self.scale = min(1.0, self.scale + self.dt / max(s.resume_ramp_cycles * ct, self.dt))
            if self.scale >= 1.0:
                self.state = "walking"
        elif self.state == "stopping":
            self.scale = max(0.0, self.scale - self.dt / s.stop_fade_s)
            if self.scale <= 0.0:
                self.state, self.recognized = "standing", 0
                self.stopped_at, self.just_stopped = now, True
        elif self.state == "standing":
            self.scale = 0.0
        return self.scale


class PhaseSmoother:
    """The gait phase (%) without the jump at a gait event; see the module's docstring."""

    def __init__(self, correction_cycles: float, dt: float) -> None:
        self.correction = correction_cycles
        self.dt = dt  # s, the tick
        self._out: float | None = None
        self._raw: float | None = None
        self._offset = 0.0  # %, what is still to be taken out
        self._t_event = 0.0
        self._span = 0.0  # s, over which the offset is taken out

    def phase(self, now: float, raw: float | None, event: bool, cycle_s: float | None) -> float | None:
        """The smoothed phase at ``now`` from the detector's ``raw`` phase; ``event``: the
        phase's own leg had its gait event at this tick; ``cycle_s`` the last cycle time."""
        if raw is None:
            self._out = self._raw = None
            self._offset = 0.0
            return None
        if event and self._out is not None and self._raw is not None and self.correction > 0 and cycle_s:
            # Where the phase would be now without the event: the last output carried on by one tick.
            carried = self._out + 100.0 * self.dt / cycle_s
            self._offset = (carried - raw + 50.0) % 100.0 - 50.0
            self._t_event = now
            self._span = self.correction * cycle_s
        self._raw = raw
        if self._offset and self._span > 0:
            w = 1.0 - (now - self._t_event) / self._span
            if w <= 0.0:
                self._offset = 0.0
            else:
                self._out = (raw + self._offset * w) % 100.0
                return self._out
        self._out = raw
        return raw

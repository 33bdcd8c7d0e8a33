"""The simulated wearer's legs: speed schedules and a human hip trajectory.

The thigh angle (rad, flexion positive) of the left leg at gait phase ``phi`` (%, 0 at
heel strike) is ``q_h = off + A cos(th) + 0.15 A sin(2 th)``, ``th = 2 pi phi / 100``, with
amplitude ``A = 0.2 + 0.15 v`` rad, which follows a change of speed through a first-order lag
of ``AMP_LAG_S`` (the thigh's angle stays continuous). It crosses its mean downwards at
exactly 25 %, the daemon's default ``event_phase_pct``. The right thigh lags by 50 %.

Cadence follows the daemon's own speed model inverted, ``T = ln((v - B)/A) / K``, with a
stride-to-stride variability ``stride_cv``; a new cycle time is drawn at every heel
strike from the speed in force then, so a speed change takes effect at the next stride.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from exo_daemon.gait.cycle_detector import cycle_from_speed

if TYPE_CHECKING:
    from exo_daemon.settings import GaitSettings


AMP_LAG_S = 0.1  # s, the first-order lag of the hip amplitude after a change of pace


class SpeedSchedule:
    """Walking speed (m/s) as a function of distance walked."""

    def speed_at(self, distance_m: float) -> float:
        raise NotImplementedError


class Standing(SpeedSchedule):
    """The wearer stands still with both legs straight (hip angle 0), as when the encoders
    are zeroed (``exo motors zero``)."""

    def speed_at(self, distance_m: float) -> float:
        return 0.0


@dataclass
class Treadmill(SpeedSchedule):
    speed_mps: float

    def speed_at(self, distance_m: float) -> float:
        return self.speed_mps


@dataclass
class OutdoorRoute(SpeedSchedule):
    """Slow / normal / fast segments over ``length_m`` (the paper's 800 m route), then repeat."""

    length_m: float = 800.0
    segments: tuple[tuple[float, float], ...] = ((0.25, 1.0), (0.25, 0.6), (0.25, 1.4), (0.25, 1.0))

    def speed_at(self, distance_m: float) -> float:
        frac = (distance_m % self.length_m) / self.length_m
        acc = 0.0
        for share, v in self.segments:
            acc += share
            if frac < acc:
                return v
        return self.segments[-1][1]


class Walker:
    """Advances gait phase with time; gives both thighs' angle and velocity."""

    def __init__(self, schedule: SpeedSchedule, gait_settings: GaitSettings, stride_cv: float, seed: int) -> None:
        self.schedule = schedule
        self.g = gait_settings
        self.cv = stride_cv
        self.rng = np.random.default_rng([seed, 31])
        self.phase = 0.0  # %, left leg, 0 at heel strike
        self.distance = 0.0  # m
        self.standing = isinstance(schedule, Standing)
        self.speed = schedule.speed_at(0.0)
        self.cycle_time = math.inf if self.standing else self._draw_cycle()
        self.strides = 0
        self.stride_starts: list[tuple[float, float]] = []  # (time, true speed) at each heel strike
        self.t = 0.0
        self.amp = self._amp_target()  # rad, follows its target through a lag (AMP_LAG_S)
        self.amp_rate = 0.0  # rad/s

    def _draw_cycle(self) -> float:
        base = cycle_from_speed(self.speed, self.g.speed_a, self.g.speed_b, self.g.speed_k)
        return base * (1.0 + self.cv * float(self.rng.standard_normal()))

    def _amp_target(self) -> float:
        return 0.2 + 0.15 * self.speed

    def advance(self, dt: float) -> None:
        self.t += dt
        if self.standing:
            return
        # The amplitude moves to a new stride's over a lag: a thigh cannot jump (a step of
        # 0.15 dv rad at a change of pace would be a step of the strap's torque).
        w = 1.0 - math.exp(-dt / AMP_LAG_S) if dt > 0 else 0.0
        step = w * (self._amp_target() - self.amp)
        self.amp += step
        self.amp_rate = step / dt if dt > 0 else 0.0
        self.distance += self.speed * dt
        self.phase += 100.0 * dt / self.cycle_time
        if self.phase >= 100.0:
            self.phase -= 100.0
            self.speed = self.schedule.speed_at(self.distance)
            self.cycle_time = self._draw_cycle()
            self.strides += 1
            self.stride_starts.append((self.t, self.speed))

    def thigh(self, leg: str) -> tuple[float, float]:
        """(angle rad, velocity rad/s) of ``leg``'s thigh now."""
        if self.standing:
            return 0.0, 0.0
        phi = self.phase if leg == "left" else (self.phase - 50.0) % 100.0
        th = 2.0 * math.pi * phi / 100.0
        amp = self.amp
        w = 2.0 * math.pi / self.cycle_time
        shape = math.cos(th) + 0.15 * math.sin(2 * th)
        q = 0.05 + amp * shape
        qd = w * (-amp * math.sin(th) + 0.3 * amp * math.cos(2 * th)) + self.amp_rate * shape
        return q, qd

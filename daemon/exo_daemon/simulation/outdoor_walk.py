"""Outdoor walks as they happen: starts, stops, turns, slopes, curbs, a stumble, sitting down.

A :class:`Route` is a sequence of moments (:class:`Walk`, :class:`Stand`, :class:`Sit`,
:class:`Curb`, :class:`Stumble`); :func:`named_route` builds the named ones (``park``,
``town``, ``hill``, and the short ``test`` route) from a seed, so the same name and seed
give the same walk. :class:`RouteWalker` walks it: it is the simulated thighs the motor
emulator straps the exo to, with the interface of :class:`exo_daemon.simulation.walker.Walker`.

The thighs (rad, flexion positive), left leg at gait phase ``phi`` (%, 0 at heel strike):
``q = off + env A (cos th + 0.15 sin 2 th) + bumps``, ``th = 2 pi phi / 100``; the right
leg runs ``50 + delta`` % behind. Per stride (drawn at each left heel strike):

* flat ground as the treadmill walker: amplitude ``A = 0.2 + 0.15 v`` rad, cycle time
  ``T`` from the daemon's speed model inverted, with ``stride_cv`` variability; the
  amplitude varies too (``AMPLITUDE_CV`` per stride and leg);
* speed changes are gradual: at most ``accel * T`` per stride (``accel`` 0.1-0.3 m/s^2
  drawn per change; 0.3 m/s^2 when starting);
* a start from standing: the first stride at 40 % of the target speed, its amplitude
  growing from zero (``env``); a stop: one stride at 70 % and a last one at 45 %, whose
  amplitude shrinks to zero, then the legs stand together (phase frozen);
* a slope of grade ``s`` (rise / run, + uphill): the wearer takes shorter, quicker strides
  than on flat ground at the same speed: cadence is that of a flat walk at
  ``v (1 + 2.5 s)`` uphill, ``v (1 + 1.5 |s|)`` downhill; the hip is more flexed uphill
  (offset ``+1.2 s`` rad) with a wider range (``x (1 + 1.5 s)``), less flexed and narrower
  downhill (``x (1 - 1.0 |s|)``). These are assumptions in the direction the
  biomechanics literature reports (more hip flexion and range uphill, shorter strides on
  both slopes), not fitted data;
* a turn ``turn`` (+ left): the inner leg's amplitude ``x (1 - |turn|)``, the outer's
  ``x (1 + 0.5 |turn|)``, and the right leg's timing shifted by ``15 turn`` % of the cycle;
* a curb step: that stride 1.3x longer (up) or 0.75x (down), the leading leg lifted
  (+0.2 rad) or reaching down (-0.1 rad) in its swing;
* a stumble: that stride 30-50 % shorter or longer, and a sudden excursion of the swing
  leg (+0.3 rad over 0.2 s when longer: the foot lifted over the obstacle; -0.15 rad when
  shorter: the foot put down early);
* standing: weight shifting (the thighs in antiphase, 0.02-0.06 rad at 0.2-0.5 Hz) and
  small hip movements (one leg, 0.04-0.15 rad over 0.5-1.2 s, about one per 6 s);
* sitting: from standing, the hips flex to about 1.3 rad over 2 s, stay (with small
  movements), and extend back over 2 s.

Every parameter change is smoothed (two first-order lags, ``SMOOTH_S`` each), so angle and
velocity stay continuous; the thigh velocity is the angle's difference over the step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from exo_daemon.gait.cycle_detector import cycle_from_speed
from exo_daemon.simulation.walker import SpeedSchedule, Walker

if TYPE_CHECKING:
    from exo_daemon.settings import GaitSettings

AMPLITUDE_CV = 0.03  # stride-to-stride variation of the hip amplitude
SMOOTH_S = 0.08  # s, each of the two lags that smooth a parameter change
OFFSET = 0.05  # rad, mean thigh angle on flat ground and when standing
SIT_RAD = 1.3  # rad, hip flexion when seated (below the daemon's 1.6 rad joint range)
SIT_MOVE_S = 2.0  # s, sitting down and standing up each
MIN_SPEED = 0.3  # m/s, the slowest stride (the speed model's cycle stays under 2.2 s)
START_ACCEL = 0.3  # m/s^2, speed gained per second in the strides after a start


@dataclass(frozen=True)
class Walk:
    """Walk ``metres`` towards ``speed_mps`` on grade ``slope`` (+ uphill), turning ``turn`` (+ left, |turn| <= 0.3)."""

    metres: float
    speed_mps: float
    slope: float = 0.0
    turn: float = 0.0
    accel_mps2: float = 0.2  # how quickly the speed moves to this segment's


@dataclass(frozen=True)
class Stand:
    """Stop and stand for ``seconds``: weight shifting and small hip movements."""

    seconds: float


@dataclass(frozen=True)
class Sit:
    """Stop, sit down, stay seated ``seconds``, stand up."""

    seconds: float


@dataclass(frozen=True)
class Curb:
    """The next stride steps up (``up``) or down a curb."""

    up: bool


@dataclass(frozen=True)
class Stumble:
    """The next stride is ``amount`` (0.3-0.5) longer or shorter, with a sudden excursion of the swing leg."""

    longer: bool
    amount: float


Moment = Walk | Stand | Sit | Curb | Stumble


@dataclass(frozen=True)
class Route(SpeedSchedule):
    """A named walk: its moments in order (picklable: the motors' process gets it)."""

    name: str
    seed: int
    moments: tuple[Moment, ...]

    @property
    def length_m(self) -> float:
        return sum(m.metres for m in self.moments if isinstance(m, Walk))

    def speed_at(self, distance_m: float) -> float:
        """The target speed (m/s) of the walk segment at ``distance_m`` (the last one beyond the route)."""
        acc, v = 0.0, 0.0
        for m in self.moments:
            if isinstance(m, Walk):
                acc += m.metres
                v = m.speed_mps
                if distance_m < acc:
                    return v
        return v

    def describe(self) -> str:
        kinds: dict[str, int] = {}
        for m in self.moments:
            kinds[type(m).__name__.lower()] = kinds.get(type(m).__name__.lower(), 0) + 1
        return f"{self.name} (seed {self.seed}, {self.length_m:.0f} m; " + ", ".join(f"{n} {k}" for k, n in kinds.items()) + ")"


ROUTES = ("park", "town", "hill", "test", "hilltown")


def named_route(name: str, seed: int = 0) -> Route:
    """The route ``name`` (one of :data:`ROUTES`) laid out from ``seed``: the same pair, the same walk.

    * ``park``: a ~600 m flat loop: gradual changes of pace on curving paths, a stop to
      look, a bench to sit on, a stumble on a root;
    * ``town``: ~700 m on flat pavements: crossings (stop, wait 5-40 s, curb down, cross,
      curb up), corners (sharp turns), changes of pace, a stumble;
    * ``hill``: ~600 m: flat approach, 150-200 m up at 5-9 %, a rest at the top, down
      again at 5-9 %, flat home;
    * ``test``: ~45 m for the tests: start, walk, stumble, curb, stand, walk, sit, walk;
    * ``hilltown``: ~600 m of streets on a hillside: blocks up or down at 3-8 % with changes
      of pace, crossings on the flat between them (stop, wait, curb down, cross, curb up),
      a corner on a slope, a stumble on the way down.
    """
    if name not in ROUTES:
        raise ValueError(f"unknown route {name!r}: one of {', '.join(ROUTES)}")
    rng = np.random.default_rng([seed, 19, ROUTES.index(name)])
    u = rng.uniform
    m: list[Moment] = [Stand(float(u(3.0, 5.0)))]  # every walk starts from standing

    def walk(metres: float, v: float, slope: float = 0.0, turn: float = 0.0) -> None:
        m.append(Walk(float(metres), float(v), float(slope), float(turn), float(u(0.1, 0.3))))

    if name == "park":
        paces = [u(0.9, 1.2), u(1.2, 1.45), u(0.75, 0.95), u(1.0, 1.3)]
        walk(u(60, 90), paces[0])
        walk(u(30, 50), paces[0], turn=u(0.05, 0.12))
        walk(u(50, 80), paces[1])
        m.append(Stumble(longer=bool(rng.integers(2)), amount=float(u(0.3, 0.5))))
        walk(u(40, 60), paces[1], turn=-u(0.05, 0.12))
        m.append(Stand(float(u(15, 40))))
        walk(u(60, 90), paces[2])
        walk(u(30, 50), paces[2], turn=u(0.05, 0.12))
        m.append(Sit(float(u(30, 60))))
        walk(u(80, 110), paces[3])
        walk(u(30, 50), paces[3], turn=-u(0.05, 0.12))
        walk(u(40, 60), paces[0])
    elif name == "town":
        for i in range(4):
            walk(u(80, 130), u(1.0, 1.45))
            walk(u(8, 12), u(0.9, 1.1), turn=float(rng.choice([-1, 1])) * u(0.15, 0.3))  # a corner
            walk(u(30, 60), u(1.0, 1.4))
            m.append(Stand(float(u(5, 40))))  # waiting at a crossing
            m.append(Curb(up=False))
            walk(u(8, 14), u(1.1, 1.4))  # across the road
            m.append(Curb(up=True))
            if i == 1:
                m.append(Stumble(longer=bool(rng.integers(2)), amount=float(u(0.3, 0.5))))
        walk(u(40, 70), u(0.9, 1.2))
    elif name == "hill":
        up, down = u(0.05, 0.09), -u(0.05, 0.09)
        walk(u(80, 120), u(1.0, 1.3))
        walk(u(150, 200), u(0.75, 0.95), slope=up)
        m.append(Stand(float(u(20, 45))))
        walk(u(150, 200), u(0.95, 1.15), slope=down)
        walk(u(80, 120), u(1.0, 1.3))
    elif name == "hilltown":
        grades = [u(0.03, 0.08), u(0.03, 0.08), -u(0.03, 0.08), -u(0.03, 0.08)]
        for i, gr in enumerate(grades):
            walk(u(20, 40), u(1.0, 1.3))  # the flat by the crossing
            walk(u(50, 90), u(0.8, 1.0) if gr > 0 else u(1.0, 1.25), slope=gr)
            walk(u(8, 12), u(0.8, 1.0), slope=gr, turn=float(rng.choice([-1, 1])) * u(0.1, 0.25))  # a corner on the slope
            walk(u(30, 60), u(0.85, 1.05) if gr > 0 else u(1.0, 1.3), slope=gr)
            if i == 2:
                m.append(Stumble(longer=bool(rng.integers(2)), amount=float(u(0.3, 0.5))))
            walk(u(10, 20), u(1.0, 1.2))
            m.append(Stand(float(u(5, 30))))
            m.append(Curb(up=False))
            walk(u(8, 14), u(1.1, 1.4))
            m.append(Curb(up=True))
        walk(u(30, 50), u(0.9, 1.2))
    elif name == "test":
        walk(14, 1.0)
        m.append(Stumble(longer=True, amount=0.4))
        walk(6, 1.0)
        m.append(Curb(up=True))
        walk(5, 1.1)
        m.append(Stand(8.0))
        walk(10, 1.0)
        m.append(Sit(6.0))
        walk(10, 1.2)
    return Route(name, seed, tuple(m))


def treadmill_route(speed_mps: float, grade: float, seconds: float, seed: int = 0) -> Route:
    """A treadmill at ``speed_mps`` and ``grade`` (rise / run, + uphill) for ``seconds`` after
    3 s standing, walked by the route walker (its stride-to-stride variability and slope
    model): what a wearer's calibration recording on an inclinable treadmill sees."""
    return Route("treadmill", seed, (Stand(3.0), Walk(speed_mps * seconds, speed_mps, grade, 0.0, START_ACCEL)))


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


@dataclass
class _Bump:
    """A smooth excursion ``height sin^2(pi (t - t0) / dur)`` of one leg's angle (rad)."""

    leg: str
    t0: float
    dur: float
    height: float

    def at(self, t: float) -> float:
        x = (t - self.t0) / self.dur
        return self.height * math.sin(math.pi * x) ** 2 if 0.0 < x < 1.0 else 0.0


@dataclass
class _Smoothed:
    """A parameter following its target through two first-order lags (continuous value and rate)."""

    value: float
    mid: float = field(default=0.0)
    target: float = field(default=0.0)

    def __post_init__(self) -> None:
        self.mid = self.target = self.value

    def step(self, a: float) -> float:
        """One step of weight ``a = 1 - exp(-h / SMOOTH_S)`` for a step of ``h`` s."""
        self.mid += a * (self.target - self.mid)
        self.value += a * (self.mid - self.value)
        return self.value


@dataclass
class WearerState:
    """What the wearer is doing now, for benchmarks: ``activity`` walk / stand / sit, and the
    kind of the current stride (normal, first, slowing, last, curb, stumble, turn)."""

    activity: str
    stride: str
    slope: float


class RouteWalker:
    """Walks a :class:`Route`; the thighs of the simulated wearer (interface of ``Walker``).

    ``stride_starts`` lists ``(time s, speed m/s)`` at each left heel strike as ``Walker``
    does; ``log`` lists ``(time s, what)`` of every moment's start (``walk``, ``stop``
    when the last stride has ended, ``stand``, ``sit``, ``curb``, ``stumble``) for benchmarks.
    """

    def __init__(self, route: Route, gait_settings: GaitSettings, stride_cv: float, seed: int) -> None:
        self.route = route
        self.g = gait_settings
        self.cv = stride_cv
        self.rng = np.random.default_rng([seed, 43])
        self.t = 0.0
        self.phase = 0.0  # %, left leg, 0 at heel strike
        self.distance = 0.0  # m
        self.speed = 0.0  # m/s, true, this stride's
        self.cycle_time = 1.0  # s, this stride's
        self.strides = 0
        self.stride_starts: list[tuple[float, float]] = []
        self.stride_kinds: list[str] = []  # of each stride in stride_starts
        self.stride_slopes: list[float] = []
        self.log: list[tuple[float, str]] = []
        self.finished_at: float | None = None  # s, when the wearer stood at the route's end
        self.activity = "stand"
        self.stride_kind = "none"
        self.slope = 0.0
        self._i = -1  # index of the current moment
        self._seg_start_d = 0.0
        self._seg_end_t = 0.0  # s, when a stand or sit ends
        self._seg_start_t = 0.0
        self._stopping: list[str] = []  # the strides left before a stop
        self._pending: list[Moment] = []  # curb / stumble for the next stride
        self._walk: Walk | None = None
        self._bumps: list[_Bump] = []
        self._amp = {leg: _Smoothed(0.0) for leg in ("left", "right")}
        self._off = {leg: _Smoothed(OFFSET) for leg in ("left", "right")}
        self._delta = _Smoothed(0.0)
        self._sit = 0.0  # rad, the posture's extra flexion
        self._shift = (0.0, 0.0)  # (amplitude rad, frequency Hz) of weight shifting
        self._q = {"left": OFFSET, "right": OFFSET}
        self._qd = {"left": 0.0, "right": 0.0}
        self._a_dt, self._a = math.nan, 0.0  # step (s) and weight of the smoothing lags
        self._next_moment()

    # --- moments ------------------------------------------------------------------------
    def _next_moment(self) -> None:
        """Go on to the next moment of the route (after the last: stand for good)."""
        self._i += 1
        mo = self._moment()
        if isinstance(mo, (Curb, Stumble)):
            self._pending.append(mo)
            self._next_moment()
        elif isinstance(mo, Walk):
            self._walk = mo
            self._seg_start_d = self.distance
            if self.activity != "walk":
                self._start_walking()
        else:
            self._walk = None
            if self.activity == "walk":
                self._stopping = ["slowing", "last"]  # the stand or sit begins after these strides
            else:
                self._begin_stand(mo.seconds, sit=isinstance(mo, Sit))

    def _moment(self) -> Moment:
        """The current moment; after the route's last, standing for good."""
        return self.route.moments[self._i] if self._i < len(self.route.moments) else Stand(math.inf)

    def _start_walking(self) -> None:
        self.activity = "walk"
        self.phase = 0.0
        self.log.append((self.t, "walk"))
        self._plan_stride(first=True)

    def _begin_stand(self, seconds: float, sit: bool) -> None:
        was_walking = self.activity == "walk"
        self.activity = "sit" if sit else "stand"
        self.stride_kind = "none"
        self.speed = 0.0
        self.phase = 0.0
        if was_walking:
            self.log.append((self.t, "stop"))
        self.log.append((self.t, self.activity))
        self._seg_start_t = self.t
        if not math.isfinite(seconds):
            self.finished_at = self.t
        total = seconds + (2 * SIT_MOVE_S if sit else 0.0)
        self._seg_end_t = self.t + total
        for leg in ("left", "right"):
            self._amp[leg].target = 0.0
            self._off[leg].target = OFFSET
        self._delta.target = 0.0
        u = self.rng.uniform
        self._shift = (float(u(0.02, 0.06)), float(u(0.2, 0.5)))
        if math.isfinite(total):  # small hip movements, well inside the stand
            for _ in range(int(self.rng.poisson(max(total - 3.0, 0.0) / 6.0))):
                dur = float(u(0.5, 1.2))
                t0 = self.t + float(u(1.0, max(total - 1.0 - dur, 1.0)))
                leg = "left" if self.rng.integers(2) else "right"
                self._bumps.append(_Bump(leg, t0, dur, float(u(0.04, 0.15))))

    # --- strides ------------------------------------------------------------------------
    def _plan_stride(self, first: bool = False) -> None:
        """The stride that begins now (a left heel strike): speed, cycle time, hip targets."""
        seg = self._walk
        kind = "first" if first else "normal"
        if self._stopping:
            kind = self._stopping.pop(0)
        target = seg.speed_mps if seg is not None else self.speed
        slope = seg.slope if seg is not None else self.slope
        turn = seg.turn if seg is not None and kind in ("normal", "first") else 0.0
        prev = self.speed if self.speed > 0 else target
        if kind == "first":
            v = 0.4 * target
        elif kind == "slowing":
            v = 0.7 * prev
        elif kind == "last":
            v = 0.45 * prev
        else:
            accel = START_ACCEL if self.stride_kind in ("first",) or self._recent_start() else (seg.accel_mps2 if seg else 0.2)
            step = accel * self.cycle_time
            v = prev + max(-step, min(step, target - prev))
        v = max(v, MIN_SPEED)
        self.slope = slope
        cadence_v = v * (1.0 + (2.5 * slope if slope > 0 else 1.5 * -slope))
        g = self.g
        base = cycle_from_speed(cadence_v, g.speed_a, g.speed_b, g.speed_k)
        ct = base * (1.0 + self.cv * float(self.rng.standard_normal()))
        amp = (0.2 + 0.15 * v) * (1.0 + (1.5 * slope if slope > 0 else -1.0 * -slope))
        amps = {leg: amp * (1.0 + AMPLITUDE_CV * float(self.rng.standard_normal())) for leg in ("left", "right")}
        if turn:
            inner, outer = ("left", "right") if turn > 0 else ("right", "left")
            amps[inner] *= 1.0 - abs(turn)
            amps[outer] *= 1.0 + 0.5 * abs(turn)
            kind = "turn" if kind == "normal" else kind
        self._delta.target = 15.0 * turn
        special = self._pending.pop(0) if self._pending and kind in ("normal", "turn") else None
        if isinstance(special, Curb):
            kind = "curb"
            ct *= 1.3 if special.up else 0.75
            self._bumps.append(_Bump("left", self.t + 0.55 * ct, 0.4 * ct, 0.2 if special.up else -0.1))
            self.log.append((self.t, "curb"))
        elif isinstance(special, Stumble):
            kind = "stumble"
            ct *= 1.0 + special.amount if special.longer else 1.0 - special.amount
            ct = max(ct, g.min_cycle_s * 0.9)
            self._bumps.append(_Bump("left", self.t + 0.62 * ct, 0.2, 0.3 if special.longer else -0.15))
            self.log.append((self.t, "stumble"))
        for leg in ("left", "right"):
            self._amp[leg].target = amps[leg]
            self._off[leg].target = OFFSET + 1.2 * slope
        self.stride_kind = kind
        self.speed = v
        self.cycle_time = ct
        self.strides += 1
        self.stride_starts.append((self.t, v))
        self.stride_kinds.append(kind)
        self.stride_slopes.append(slope)

    def _recent_start(self) -> bool:
        """Within the first strides after a start (the wearer gets up to pace quicker)."""
        starts = [t for t, what in self.log if what == "walk"]
        return bool(starts) and self.t - starts[-1] < 3.0

    def _heel_strike(self) -> None:
        """The left leg's stride ended."""
        if self.stride_kind == "last":
            mo = self._moment()
            assert isinstance(mo, (Stand, Sit))
            self._begin_stand(mo.seconds, sit=isinstance(mo, Sit))
            return
        seg = self._walk
        if seg is not None and self.distance - self._seg_start_d >= seg.metres and not self._stopping:
            self._next_moment()
            if self.activity != "walk":
                return
        self._plan_stride()

    # --- time ---------------------------------------------------------------------------
    def advance(self, dt: float) -> None:
        self.t += dt
        t = self.t
        if self.activity == "walk":
            self.distance += self.speed * dt
            self.phase += 100.0 * dt / self.cycle_time
            if self.phase >= 100.0:
                self.phase -= 100.0
                self._heel_strike()
        elif t >= self._seg_end_t:
            self._next_moment()
        if self.activity == "sit":
            x = t - self._seg_start_t
            rise = _smoothstep(x / SIT_MOVE_S)
            fall = _smoothstep((self._seg_end_t - t) / SIT_MOVE_S)
            self._sit = (SIT_RAD - OFFSET) * min(rise, fall)
        else:
            self._sit = 0.0
        self._update_thighs(dt)

    def _envelope(self) -> float:
        """The amplitude's share (0-1) in a first or last stride, 1 otherwise, 0 when not walking."""
        if self.activity != "walk":
            return 0.0
        if self.stride_kind == "first":
            return _smoothstep(self.phase / 60.0)
        if self.stride_kind == "last":
            return 1.0 - _smoothstep((self.phase - 40.0) / 60.0)
        return 1.0

    def _update_thighs(self, dt: float) -> None:
        t = self.t
        env = self._envelope()
        if dt != self._a_dt:  # the lag's weight, recomputed only when the step changes
            self._a_dt, self._a = dt, (1.0 - math.exp(-dt / SMOOTH_S) if dt > 0 else 0.0)
        a = self._a
        delta = self._delta.step(a)
        shift_amp, shift_f = self._shift
        shift = 0.0
        if self.activity in ("stand", "sit") and math.isfinite(self._seg_end_t):
            ramp = min(_smoothstep((t - self._seg_start_t) / 1.5), _smoothstep((self._seg_end_t - t) / 1.5))
            shift = ramp * shift_amp * math.sin(2.0 * math.pi * shift_f * (t - self._seg_start_t))
            if self.activity == "sit":
                shift *= 0.3
        elif self.activity == "stand":  # the route's end: standing for good, shifting weight
            ramp = _smoothstep((t - self._seg_start_t) / 1.5)
            shift = ramp * shift_amp * math.sin(2.0 * math.pi * shift_f * (t - self._seg_start_t))
        if self._bumps:
            self._bumps = [b for b in self._bumps if t < b.t0 + b.dur]
        bumps = self._bumps
        for leg, sign in (("left", 1.0), ("right", -1.0)):
            amp = self._amp[leg].step(a)
            off = self._off[leg].step(a)
            phi = self.phase if leg == "left" else (self.phase - 50.0 - delta) % 100.0
            th = 2.0 * math.pi * phi / 100.0
            q = off + self._sit + sign * shift + env * amp * (math.cos(th) + 0.15 * math.sin(2.0 * th))
            if bumps:
                q += sum(b.at(t) for b in bumps if b.leg == leg)
            self._qd[leg] = (q - self._q[leg]) / dt if dt > 0 else 0.0
            self._q[leg] = q

    def thigh(self, leg: str) -> tuple[float, float]:
        """(angle rad, velocity rad/s) of ``leg``'s thigh now."""
        return self._q[leg], self._qd[leg]

    def moment(self) -> WearerState:
        return WearerState(self.activity, self.stride_kind, self.slope)


def walker_for(schedule: SpeedSchedule, gait_settings: GaitSettings, stride_cv: float, seed: int) -> Walker | RouteWalker:
    """The simulated thighs for ``schedule``: a :class:`RouteWalker` on a :class:`Route`, the
    steady :class:`exo_daemon.simulation.walker.Walker` on a treadmill or the 800 m pace route."""
    if isinstance(schedule, Route):
        return RouteWalker(schedule, gait_settings, stride_cv, seed)
    return Walker(schedule, gait_settings, stride_cv, seed)

"""The deadline-based control loop: one tick = read replies -> gait/speed -> desired torque
-> NDOB -> PD -> limiter -> send.

Deadlines are ``start + k * period`` on the clock the loop is given; a tick that ends
after its deadline counts as a miss and the next tick waits for the first deadline still
ahead (no burst to catch up).
Each sample is first completed by the annotators the loop is given (what its motors' backend
knows beyond the replies), then offered to the observers through ``offer()``; neither may
block (see :mod:`exo_daemon.control.observers`), and one that raises is dropped, never the tick.
"""

from __future__ import annotations

import gc
import logging
import math
import sys
import time
from dataclasses import dataclass, field

from exo_daemon.control.active_profile import ActiveProfile
from exo_daemon.control.clock import Clock, DeadlineSchedule
from exo_daemon.control.interaction_control import LegController
from exo_daemon.control.observers import LegSample, Observer, SampleAnnotator, TickSample
from exo_daemon.control.realtime_thread import RealtimeThread
from exo_daemon.control.safety import SafetyContext, State, Supervisor
from exo_daemon.gait.cycle_detector import GaitDetector
from exo_daemon.gait.fit_worker import FitWorker
from exo_daemon.gait.overrun import CycleOverrun, OverrunSpeed
from exo_daemon.gait.slope import HipSlope
from exo_daemon.gait.speed import StrideSpeed
from exo_daemon.gait.speed_fusion import FusedSpeed
from exo_daemon.gait.stride_acceleration import StrideAccelerationModel
from exo_daemon.gait.stride_learning import StrideErrorLearning
from exo_daemon.gait.stride_series import DeferredFit
from exo_daemon.gait.walking import PhaseSmoother, WalkingGate
from exo_daemon.motors.can_ak80 import AK80Driver
from exo_daemon.settings import ActuatorSettings, ControlSettings, DynamicsSettings, GaitSettings, SafetySettings
from exo_protocol.profile_curve import PhaseCurve
from exo_protocol.torque_convention import joint_sign

log = logging.getLogger("exo.loop")
LEGS = ("left", "right")


MAX_OVERRUNS_KEPT = 200


def _both_legs(curve: PhaseCurve, phase: float, fixed_offset_pct: float | None, sign: float) -> tuple[float, float]:
    """Left and right desired torque (Nm, joint convention: flexion +) at the left leg's ``phase``
    (%): the right leg runs ``(a3 - a1) %`` behind as the paper states, or ``fixed_offset_pct``
    when configured. ``sign`` (+1 or -1, :func:`exo_protocol.torque_convention.joint_sign` of
    ``control.profile_positive``) maps the profile's convention into the joint's: the one place
    where a profile becomes a joint torque."""
    offset = (curve.params[4] - curve.params[0]) if fixed_offset_pct is None else fixed_offset_pct
    return sign * curve(phase), sign * curve(phase - offset)


@dataclass(frozen=True)
class OverrunTick:
    """Where the time of a tick that began on time and still missed its deadline went (s).

    ``late``: how long after it was due the tick began (under half a period, or it
    would be a late start); ``read`` the replies (``driver.poll``: system calls);
    ``control`` gait, supervisor, profile, NDOB, PD and limiter (Python only); ``send`` the
    two commands (system calls); ``fit`` a stride fit after the sends (0 on most ticks);
    ``publish`` the sample and its observers; ``after`` from the end of the tick's work to
    the check of its deadline (the thread was not running).
    """

    t: float
    late: float
    read: float
    control: float
    send: float
    fit: float
    publish: float
    after: float


@dataclass
class LoopStats:
    """Counts of a run. ``late_starts`` are the misses whose tick began more than half a
    period after it was due (the thread was not running); the others overran (see
    :class:`exo_daemon.control.clock.DeadlineSchedule`). ``max_late_s``: the latest tick start (s after
    it was due)."""

    ticks: int = 0
    deadline_misses: int = 0
    late_starts: int = 0
    max_late_s: float = 0.0
    overrun_ticks: list[OverrunTick] = field(default_factory=list)  # the first MAX_OVERRUNS_KEPT of them


class ControlLoop:
    """The daemon's 1 kHz loop over one driver, on the clock it is given.

    Each part gets its own config section: ``control`` (rate, gains, filters, stride
    models), ``gait`` (detector, speed model), ``safety`` (timeouts, ramp, joint range),
    ``actuator`` (the limiter) and ``dynamics`` (the link model). ``annotators`` complete
    each tick's sample before the ``observers`` receive it.
    """

    def __init__(
        self,
        *,
        control: ControlSettings,
        gait: GaitSettings,
        safety: SafetySettings,
        actuator: ActuatorSettings,
        dynamics: DynamicsSettings,
        driver: AK80Driver,
        clock: Clock,
        profile: ActiveProfile,
        supervisor: Supervisor | None = None,
        observers: list[Observer] | None = None,
        annotators: list[SampleAnnotator] | None = None,
    ) -> None:
        self.control, self.gait_settings, self.safety = control, gait, safety
        self.driver = driver
        self.clock = clock
        self.profile = profile
        self.dt = 1.0 / control.rate_hz
        self._joint_sign = joint_sign(control.profile_positive)  # profile torque -> joint torque (flexion +)
        self.supervisor = supervisor or Supervisor.from_settings(safety, actuator)
        self.observers: list[Observer] = list(observers or [])
        self.annotators: list[SampleAnnotator] = list(annotators or [])
        self.legs = {leg: LegController(control, dynamics, actuator, self.dt) for leg in LEGS}
        self.gait = {leg: GaitDetector(gait, self.dt) for leg in LEGS}
        self.walking = WalkingGate(gait, self.dt)
        self.stride_speed = StrideSpeed(gait)
        self.fused_speed = FusedSpeed(gait) if gait.speed_estimator == "fused" else None
        self.overrun = CycleOverrun(gait.hysteresis_rad, gait.max_cycle_s) if gait.speed_overrun and self.fused_speed is None else None
        self.overrun_speed = OverrunSpeed(gait, self.dt)
        self.slope = HipSlope(gait) if gait.slope_correction and self.fused_speed is None else None  # the fused model has its own
        self.phase_smoother = PhaseSmoother(gait.phase_correction_cycles, self.dt)
        self._left_event = False  # the left leg's gait event fell on this tick (the phase's leg)
        c = control
        self.stride_model = {
            leg: StrideAccelerationModel(self.dt, gait.max_cycle_s, c.stride_harmonics, c.stride_lead_s, c.stride_blend) for leg in LEGS
        }
        self.learning = {
            leg: StrideErrorLearning(
                self.dt, gait.max_cycle_s, c.learning_harmonics, c.learning_gain, c.learning_delay_s, c.learning_limit_nm
            )
            for leg in LEGS
        }
        self._stride_fits: list[DeferredFit] = [*self.stride_model.values(), *self.learning.values()]
        self._fitter: FitWorker | None = None  # real time only (control.fit_thread)
        self._fit_wait: tuple[DeferredFit, object, int] | None = None  # (part, its pending stride, tick handed over)
        self._profile_version = -1
        self._speed_cycle: tuple[float | None, float | None] | None = None
        self._q = {leg: 0.0 for leg in LEGS}  # rad, this tick's angles
        self._qd = {leg: 0.0 for leg in LEGS}  # rad/s
        self._ctx = SafetyContext(0.0, 0.0, {}, {}, {}, self._q)
        self.stats = LoopStats()
        self.started_at: float | None = None
        self._stop = False
        self._shutdown_started: float | None = None
        self.last_sample: TickSample | None = None
        self.health_tick = 0  # bumps every tick: the systemd watchdog reads it
        self._curve: PhaseCurve | None = None  # the curve applied at the last tick
        self._blend_from: PhaseCurve | None = None  # the curve being faded out after a change
        self._blend_start = 0.0
        self._sections = (0.0, 0.0, 0.0, 0.0, 0.0)  # s: read, control, send, fit, publish of the last tick
        self._stall_s = 0.0  # s, a stall asked for by request_stall
        self._last_tick_t: float | None = None  # s, when the previous tick began (this run)

    # --- requests from other threads / signal handlers ---------------------------------
    def request_stall(self, seconds: float) -> None:
        """Commissioning only (``safety.stall_test_signal``): the loop sends zero torque, then
        stops ticking for ``seconds``, so that the systemd watchdog's restart can be seen. The
        replies are stale when it resumes, so it resumes in fault."""
        self._stall_s = seconds

    def request_stop(self) -> None:
        """Begin the shutdown sequence: ramp to zero, send zero, exit motor mode."""
        self._stop = True

    @property
    def stopping(self) -> bool:
        return self._stop

    # --- the tick -------------------------------------------------------------------
    def speed_estimate(self, now: float = 0.0) -> tuple[float | None, float | None]:
        """(speed m/s, cycle time s) at ``now`` (s): from the whole stride (``gait.speed_estimator:
        fused``, :mod:`exo_daemon.gait.speed_fusion`), the recognized strides (``stride``,
        :mod:`exo_daemon.gait.speed`) or both legs' detectors (``cadence``, the paper)."""
        if self.fused_speed is not None:
            return self.fused_speed.speed(now)
        if self.gait_settings.speed_estimator == "stride":
            return self.stride_speed.speed()
        legs = [g for g in self.gait.values() if g.cycle_time is not None]
        if not legs:
            return None, None
        cts = [g.cycle_time for g in legs if g.cycle_time is not None]
        ct = sum(cts) / len(cts)
        g = self.gait_settings
        if len(cts) == 2 and abs(cts[0] - cts[1]) > g.change_threshold_pct / 100.0 * ct:
            # The legs disagree: a change of pace is under way; trust the leg that saw it last.
            ct = max(legs, key=lambda d: d.last_event or 0.0).cycle_time or ct
        return g.speed_a * math.exp(g.speed_k * ct) + g.speed_b, ct

    def tick(self, now: float, scale: float = 1.0) -> TickSample:
        """One tick at loop time ``now`` (s); ``scale`` in [0, 1] multiplies every command (the shutdown ramp)."""
        t0 = time.perf_counter()
        event = self._read_joints(now)
        t_read = time.perf_counter()
        if event or self._speed_cycle is None or self.fused_speed is not None:  # the fused estimate moves within a stride
            self._speed_cycle = self.speed_estimate(now)
        share = self.walking.update(now)
        if self.walking.just_stopped:  # standing now: the next walk's speed starts afresh
            for g in self.gait.values():
                g.forget()
            self.stride_speed.forget()
            if self.fused_speed is not None:
                self.fused_speed.forget()
            if self.overrun is not None:
                self.overrun.forget()
                self.overrun_speed.forget()
            if self.slope is not None:
                self.slope.forget()
            self._speed_cycle = self.speed_estimate(now)
        speed, cycle = self._speed_cycle
        if self.overrun is not None and cycle is not None and speed is not None:  # a cycle outlasting the estimator's: slower now
            speed, cycle = self.overrun_speed.speed(speed, cycle, self.overrun.floor(now))
        if self.slope is not None and speed is not None:  # the paper's model reads fast on a slope
            speed = self.slope.corrected(speed)
        left = self.gait["left"]
        phase = self.phase_smoother.phase(now, left.phase(now), self._left_event, left.last_cycle_time)
        state = self.supervisor.evaluate(self._ctx)
        assist, tau_d = self._desired_torque(now, state, speed, phase)
        assist = assist and share > 0.0
        commands = self._law(now, tau_d, assist, scale * share, learn_ok=share >= 1.0)
        t_computed = time.perf_counter()
        self._send(commands)
        t_sent = time.perf_counter()
        if not event:  # an event's own tick already did the event's work
            self._fit_one(now)
        t_fit = time.perf_counter()
        sample = self._sample(now, state, phase, cycle, speed, tau_d, commands, scale * share, event, t_fit - t0)
        sample = self._publish(sample)
        self._sections = (t_read - t0, t_computed - t_read, t_sent - t_computed, t_fit - t_sent, time.perf_counter() - t_fit)
        self.stats.ticks += 1
        self.health_tick += 1
        return sample

    def _read_joints(self, now: float) -> bool:
        """Read the motors' replies into the safety context, the gait detectors and the
        stride models; True if a gait event fell on this tick."""
        drv = self.driver
        drv.poll(now)
        # One context, refilled in place every tick: the supervisor reads it and keeps nothing.
        ctx, q, qd = self._ctx, self._q, self._qd
        ctx.now = now
        ctx.started_at = self.started_at if self.started_at is not None else now
        ctx.consecutive_send_errors = drv.health.consecutive_send_errors
        ctx.tick_gap_s = 0.0 if self._last_tick_t is None else now - self._last_tick_t
        self._last_tick_t = now
        ctx.assisting = self.supervisor.state == State.ASSIST
        event = self._left_event = False
        gate = self.walking
        for leg in LEGS:
            st = drv.status[leg].last
            ctx.reply_age[leg] = drv.reply_age(leg, now)
            if st is None:
                q[leg] = qd[leg] = 0.0
                ctx.motor_error[leg], ctx.temperature[leg] = 0, math.nan
                continue
            q[leg], qd[leg] = st.position, st.velocity
            ctx.motor_error[leg], ctx.temperature[leg] = st.error, st.temperature
            g, model = self.gait[leg], self.stride_model[leg]
            before = g.last_event
            complete = g.update(now, st.position)
            gate.angle(leg, st.position, st.velocity)
            if g.last_event != before:
                event = True
                self._left_event |= leg == "left"
                if gate.event(leg, now) and gate.cycle_time is not None:
                    self.stride_speed.cycle(gate.cycle_time)
                usable = not gate.irregular(leg)  # a curb or a stumble must not be replayed next stride
                model.stride_event(now, complete, usable)
                self.learning[leg].stride_event(now, complete, usable)
            model.add(st.position)
            if self.overrun is not None:
                self.overrun.update(leg, now, st.position, g.reference)
            if self.fused_speed is not None:
                self.fused_speed.angle(leg, now, st.position, st.velocity, g.reference, gate.irregular(leg))
            if self.slope is not None:
                self.slope.angle(leg, now, st.position, st.velocity, g.reference, gate.irregular(leg))
        anomalies = drv.anomalies(now, self.safety.fault_reset_plausible_s)
        ctx.reply_anomaly = {leg: why for leg, (why, _) in anomalies.items()}
        ctx.reply_anomaly_age = {leg: age for leg, (_, age) in anomalies.items()}
        garbled = drv.health.malformed_frames
        ctx.malformed_frames, ctx.malformed_total, ctx.last_malformed = garbled - ctx.malformed_total, garbled, drv.health.last_malformed
        return event

    def _desired_torque(self, now: float, state: State, speed: float | None, phase: float | None) -> tuple[bool, dict[str, float]]:
        """Whether to assist, and each leg's desired interaction torque (Nm, flexion +), with the
        cross-fade from the previous profile after a change (no jump mid-stride)."""
        curve = self.profile.curve_for(speed)
        assist = state == State.ASSIST and curve is not None and phase is not None
        tau_d = {"left": 0.0, "right": 0.0}
        if curve is not self._curve:  # a new profile: fade over from the old one
            self._blend_from, self._blend_start, self._curve = self._curve, now, curve
        if not assist or curve is None or phase is None:
            return False, tau_d
        fixed, sign = self.gait_settings.right_phase_offset_pct, self._joint_sign
        tau_d["left"], tau_d["right"] = _both_legs(curve, phase, fixed, sign)
        w = (now - self._blend_start) / self.control.profile_transition_s
        if w < 1.0:  # from the previous curve, or from zero torque when there was none
            old = self._blend_from
            old_l, old_r = (0.0, 0.0) if old is None else _both_legs(old, phase, fixed, sign)
            tau_d["left"] = w * tau_d["left"] + (1.0 - w) * old_l
            tau_d["right"] = w * tau_d["right"] + (1.0 - w) * old_r
        return True, tau_d

    def _law(self, now: float, tau_d: dict[str, float], assist: bool, scale: float, learn_ok: bool = True) -> dict[str, float]:
        """NDOB, PD and limiter per leg; the limited commands (Nm), ``scale`` (0-1) times
        the law's. Learns the repeating error while one profile is applied at full assistance
        (``learn_ok``: the walking gate's share is whole)."""
        learn = assist and learn_ok and not self._stop and self.profile.version == self._profile_version
        self._profile_version = self.profile.version  # an applied profile or table: learn it afresh
        q, qd = self._q, self._qd
        commands = {}
        for leg in LEGS:
            ctl, sm, lr = self.legs[leg], self.stride_model[leg], self.learning[leg]
            commands[leg] = ctl.step(
                q[leg],
                qd[leg],
                tau_d[leg],
                enabled=assist,
                scale=scale,
                qdd_pred=sm.acceleration(now),
                qd_model=sm.velocity(now) if sm.ready else None,
                qd_model_jump=sm.take_velocity_jump(),
                learned_nm=lr.value(now) if learn else 0.0,
            )
            if learn:
                lr.add(tau_d[leg] - ctl.tau_hat_learning)
            else:
                lr.reset()
        return commands

    def _send(self, commands: dict[str, float]) -> None:
        """Both commands back to back: they leave within a few us of each other."""
        for leg in LEGS:
            self.driver.send_torque(leg, commands[leg])

    def _fit_one(self, now: float) -> None:
        """The commands are out: apply one stride model's pending fit at most, so that an
        event never piles its work into one tick."""
        for part in self._stride_fits:
            if part.pending:
                self._fit(part, now)
                return

    def _sample(
        self,
        now: float,
        state: State,
        phase: float | None,
        cycle: float | None,
        speed: float | None,
        tau_d: dict[str, float],
        commands: dict[str, float],
        scale: float,
        event: bool,
        compute_s: float,
    ) -> TickSample:
        ctx = self._ctx
        legs = {
            leg: LegSample(
                q=self._q[leg],
                qd=self._qd[leg],
                tau_d=scale * tau_d[leg],
                tau_hat=self.legs[leg].tau_hat,
                u=commands[leg],
                current=self.legs[leg].current,
                temperature=ctx.temperature[leg],
            )
            for leg in LEGS
        }
        return TickSample(
            t=now,
            state=state.value,
            phase=phase,
            cycle_time=cycle,
            speed=speed,
            legs=legs,
            faults=self.supervisor.faults,
            fault_kinds=self.supervisor.fault_kinds,
            profile_mode=self.profile.mode,
            compute_s=compute_s,
            stopping=self._stop,
            gait_event=event,
            walking=self.walking.state,
            assist_share=self.walking.scale,
        )

    def _publish(self, sample: TickSample) -> TickSample:
        """Complete ``sample`` by every annotator, then offer it to every observer; one of
        either that raises is dropped, never the tick. Returns the completed sample."""
        for ann in list(self.annotators):
            try:
                sample = ann.annotate(sample)
            except Exception:  # an annotator must never take the loop down
                log.exception("annotator %r failed and was removed", ann)
                self.annotators.remove(ann)
        self.last_sample = sample
        for obs in list(self.observers):
            try:
                obs.offer(sample)
            except Exception:  # an observer must never take the loop down
                log.exception("observer %r failed and was removed", obs)
                self.observers.remove(obs)
        return sample

    def _fit(self, part: DeferredFit, now: float) -> None:
        """Apply ``part``'s pending fit, its spectrum from the helper thread if there is one:
        hand it over on the first tick, apply it on a later one once computed, or fit here
        if the helper has not delivered within its patience."""
        fitter = self._fitter
        if fitter is None or part.spectrum_ready:
            part.update(now)
            self._fit_wait = None
            return
        wait = self._fit_wait
        if wait is None or wait[0] is not part or wait[1] is not part.pending_stride:
            self._fit_wait = (part, part.pending_stride, self.stats.ticks)
            fitter.submit(part.precompute)
        elif self.stats.ticks - wait[2] > fitter.patience_ticks:
            part.update(now)
            self._fit_wait = None

    # --- running ----------------------------------------------------------------------
    def start(self) -> None:
        self.started_at = self.clock.now()
        self.driver.enter_motor_mode()

    def run(self, duration_s: float | None = None) -> LoopStats:
        """Run until ``duration_s`` has passed or :meth:`request_stop`; then shut down safely."""
        if self.started_at is None:
            self.start()
        # Objects alive now (config, numpy, modules) never need collecting: freezing them
        # keeps the cyclic GC's full collections short inside the loop.
        gc.collect()
        gc.freeze()
        # Another Python thread (network, panel, the simulated motors) holds the GIL for up
        # to the switch interval (5 ms by default) before the loop gets it back: shorten it.
        sys.setswitchinterval(min(sys.getswitchinterval(), self.dt / 5))
        c = self.control
        realtime = self.clock.realtime
        # The helper is made before this thread takes its real-time settings, so it does not inherit them.
        self._fitter = FitWorker() if realtime and c.fit_thread else None
        rt = RealtimeThread(c.realtime_priority, c.cpu_affinity, c.cpu_latency_us) if realtime else None
        try:
            self._run(duration_s)
        finally:
            try:
                self.finish()  # zero torque and out of motor mode, even after a tick that raised
            finally:
                if rt is not None:  # this thread only: Zenoh and the panel never had the settings
                    rt.close()
                if self._fitter is not None:
                    self._fitter.close()
                    self._fitter, self._fit_wait = None, None
        return self.stats

    def _run(self, duration_s: float | None) -> None:
        self._last_tick_t = None  # a gap before this run is not a stall
        schedule = DeadlineSchedule(self.dt, self.clock.now())
        end = None if duration_s is None else schedule.next_t + duration_s
        ramp = self.safety.shutdown_ramp_s
        st = self.stats  # a second run() adds to the first's counts
        misses0, late0 = st.deadline_misses, st.late_starts
        while True:
            if self._stall_s:
                stall, self._stall_s = self._stall_s, 0.0
                log.warning("stall test: zero torque sent, the loop stops ticking for %.1f s", stall)
                self._send({leg: 0.0 for leg in LEGS})
                for leg in LEGS:
                    self.legs[leg].hold_zero()
                time.sleep(stall)
            now = self.clock.now()
            if end is not None and now >= end and not self._stop:
                self._stop = True
            scale = 1.0
            if self._stop:
                if self._shutdown_started is None:
                    self._shutdown_started = now
                    log.info("shutdown: ramping torque to zero over %.2f s", ramp)
                scale = max(0.0, 1.0 - (now - self._shutdown_started) / ramp)
            due = schedule.next_t
            self.tick(now, scale)
            if self._stop and scale <= 0.0:
                break
            end_t = self.clock.now()
            late_before = schedule.late_starts
            if schedule.tick_done(end_t, now):
                st.deadline_misses, st.late_starts = misses0 + schedule.misses, late0 + schedule.late_starts
                if schedule.late_starts == late_before and len(st.overrun_ticks) < MAX_OVERRUNS_KEPT:
                    sec = self._sections
                    st.overrun_ticks.append(OverrunTick(now, now - due, *sec, (end_t - now) - sum(sec)))
            if schedule.max_late_s > st.max_late_s:
                st.max_late_s = schedule.max_late_s
            self.clock.sleep_until(schedule.next_t)

    def finish(self) -> None:
        """Zero torque to every motor, then exit motor mode."""
        for leg in LEGS:
            self.legs[leg].u = 0.0
            self.driver.send_torque(leg, 0.0)
        self.driver.exit_motor_mode()
        log.info("shutdown complete: zero torque sent, motors out of motor mode")

"""Typed settings of the exo (``config/exo.yaml``) and the per-speed profile table
(``config/profiles.yaml``), built by the one config loader."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from exo_daemon.motors.can_ak80 import MotorLimits
from exo_protocol.config_loader import ConfigError, build, config_file, load_yaml, setting
from exo_protocol.endpoints import endpoint_problem
from exo_protocol.profile import TableRow
from exo_protocol.safe_bounds import SafeBounds
from exo_protocol.seeds import MAX_SEED
from exo_protocol.torque_convention import DEFAULT_PROFILE_POSITIVE, PROFILE_POSITIVE
from exo_protocol.wire import MAX_WEARERS, RECORDING_NAME, device_id_problem


@dataclass(frozen=True)
class MotorSettings:
    """Which motor backend the daemon drives (:mod:`exo_daemon.motors.backend`): an entry point
    of the group ``exo_pbbo.motor_backends``, by name.

    The backend has a key of its own rather than a value of ``can.interface``: that key is
    python-can's, and says how frames reach a bus; the backend says what answers them. The two
    vary apart (the ``can`` backend over ``socketcand`` to ``exo motors simulate`` is real CAN
    frames to simulated motors in another process), and a backend named by its entry point
    needs no table from interface names to backends when another one is installed.

    It has no default: whether the daemon drives real motors is never guessed. A file that
    does not name the backend (one that sets only ``can.*``, or a partial file) loads, but
    ``exo daemon run`` and ``exo motors check|zero`` refuse it; the shipped ``exo.yaml`` names
    ``simulated``. ``exo daemon sim`` always simulates.
    """

    backend: str | None = setting(
        None,
        max_len=64,
        doc="simulated: the simulated exo in the daemon's process (the shipped default); can: the AK80-9s on the bus can.* names",
    )

    def validate(self) -> None:
        from exo_daemon.motors.backend import installed_backends, unknown_backend

        if self.backend is not None and self.backend not in installed_backends():
            raise ConfigError("backend", unknown_backend(self.backend))


@dataclass(frozen=True)
class CanSettings:
    """The CAN bus of ``motors.backend: can``; the motor ids and field ranges of every backend."""

    interface: str = setting(
        "socketcan",
        choices=("socketcan", "socketcand"),
        doc="socketcan: the exo's CAN (can0); socketcand: CAN over TCP (a remote adapter, `exo motors simulate`)",
    )
    channel: str = setting("can0", max_len=64, doc="the CAN interface (socketcan) or the server's channel (socketcand)")
    host: str = setting("127.0.0.1", max_len=255, doc="socketcand only: the server's address")
    port: int = setting(29536, ge=1, le=65535, doc="socketcand only: the server's TCP port")
    connect_timeout_s: float = setting(
        2.0, gt=0, le=30.0, doc="socketcand only: s to wait for the server to connect and answer each step of its greeting"
    )
    bitrate: int = setting(1_000_000, ge=10_000, le=1_000_000)
    master_id: int = setting(0, ge=0, le=0x7FF)
    left_motor_id: int = setting(1, ge=1, le=0x7FF)
    right_motor_id: int = setting(2, ge=1, le=0x7FF)
    left_direction: int = setting(
        1, choices=(1, -1), doc="+1: the left motor's positive turn is the hip's flexion; -1: mounted mirrored (all reversed)"
    )
    right_direction: int = setting(
        1, choices=(1, -1), doc="+1: the right motor's positive turn is the hip's flexion; -1: mounted mirrored (all reversed)"
    )
    p_max: float = setting(12.5, gt=0, doc="rad, firmware position range")
    v_max: float = setting(50.0, gt=0, doc="rad/s, firmware velocity range")
    t_max: float = setting(18.0, gt=0, doc="Nm, firmware torque range")
    kp_max: float = setting(500.0, gt=0)
    kd_max: float = setting(5.0, gt=0)

    def validate(self) -> None:
        for key in ("channel", "host"):
            v = getattr(self, key)
            if not v or not all(33 <= ord(c) <= 126 for c in v) or "<" in v or ">" in v:  # socketcand frames its words in < >
                raise ConfigError(key, f"expected a name of printable ASCII without spaces or < >, got {v!r}")
        if self.left_motor_id == self.right_motor_id:
            raise ConfigError("right_motor_id", "must differ from left_motor_id")
        if self.master_id in (self.left_motor_id, self.right_motor_id):
            raise ConfigError("master_id", "must differ from the motor ids")

    def limits(self) -> MotorLimits:
        return MotorLimits(self.p_max, self.v_max, self.t_max, self.kp_max, self.kd_max)

    def directions(self) -> dict[str, int]:
        """Each leg's motor direction: +1 its shaft turns with the hip's flexion, -1 mirrored."""
        return {"left": self.left_direction, "right": self.right_direction}


@dataclass(frozen=True)
class DynamicsSettings:
    """Hip link model ``M qddot + C qdot + G(q) + tau_int = u`` (paper Table 2)."""

    inertia: float = setting(1.56e-2, gt=0, doc="M, kg m^2")
    damping: float = setting(0.0, ge=0, doc="C, Nm s/rad")
    gravity: float = setting(0.879, ge=0, doc="G(q) = gravity * sin(q), Nm")


@dataclass(frozen=True)
class ControlSettings:
    """Low-level controller (paper eq. 29 with measured changes; the paper's literal law is
    ``kp: 0.5, kd: 0.005, ndob_x: 0.3, acceleration_feedforward: encoder,
    ndob_velocity: measured, learning_gain: 0``, see exo_daemon.control.interaction_control)."""

    rate_hz: float = setting(1000.0, ge=100.0, le=2000.0)
    realtime_priority: int = setting(0, ge=0, le=99, doc="SCHED_FIFO priority of the control thread (0: normal)")
    cpu_affinity: list[int] = setting(
        [], doc="CPUs the control thread runs on in real time (empty: any); see exo_daemon.control.realtime_thread"
    )
    cpu_latency_us: int | None = setting(
        0, ge=0, doc="us, CPU wake-up latency held through /dev/cpu_dma_latency in real time (null: no request)"
    )
    fit_thread: bool = setting(
        True,
        doc="in real time, the stride fits' numpy part runs in a helper thread while the control thread sleeps",
    )
    kp: float = setting(1.0, ge=0, doc="on the torque error (paper 0.5)")
    kd: float = setting(0.0, ge=0, doc="s, on the torque-error rate (paper 0.005)")
    ndob_x: float = setting(0.07, gt=0, doc="X of the NDOB (paper 0.3)")
    acceleration_feedforward: str = setting(
        "stride",
        choices=("none", "encoder", "stride"),
        doc="M qddot from: the previous stride's Fourier series (stride), the filtered encoder (encoder, paper), or none",
    )
    ndob_velocity: str = setting(
        "stride", choices=("measured", "stride"), doc="velocity the NDOB sees: filtered motor velocity, or stride model + slow remainder"
    )
    ndob_residual_cutoff_hz: float = setting(
        8.0, gt=0, doc="cutoff of the remainder (motor velocity - stride model) for ndob_velocity: stride"
    )
    learning_gain: float = setting(0.5, ge=0, le=1, doc="stride-to-stride learning of the repeating torque error (0 = off)")
    learning_harmonics: int = setting(8, ge=1, le=30, doc="harmonics the learning may use (keep far below the strap resonance)")
    learning_delay_s: float = setting(0.003, ge=0, le=0.05, doc="s, how much later a command shows in the learning's estimate")
    learning_limit_nm: float = setting(1.5, ge=0, le=5, doc="Nm, bound of the learned correction")
    learning_observer: str = setting(
        "motor_velocity",
        choices=("control", "motor_velocity"),
        doc="the estimate the learning's error tau_d - tau_hat is taken against: the control's own NDOB (control), or a"
        " second NDOB fed with the motor's measured velocity (motor_velocity: not biased by the stride model)",
    )
    learning_ndob_x: float = setting(
        0.03,
        gt=0,
        le=0.1,
        doc="X of the learning's own NDOB (learning_observer: motor_velocity); its lag X M shifts the error it learns,"
        " so it must be fast: 0.03 lags 0.47 ms, 0.3 (the paper's X) ruins the learning",
    )
    stride_harmonics: int = setting(6, ge=1, le=20, doc="harmonics of the stride model of the hip angle")
    stride_lead_s: float = setting(0.002, ge=0, le=0.05, doc="s, the stride model is evaluated this far ahead")
    stride_blend: float = setting(1.0, gt=0, le=1, doc="weight of the newest stride in the stride model")
    angle_cutoff_hz: float = setting(40.0, gt=0)
    velocity_cutoff_hz: float = setting(150.0, gt=0)
    acceleration_cutoff_hz: float = setting(15.0, gt=0)
    error_rate_cutoff_hz: float = setting(30.0, gt=0)
    filter_order: int = setting(2, ge=1, le=4)
    profile_transition_s: float = setting(0.3, gt=0, le=5, doc="cross-fade between profiles when one is applied")
    profile_positive: str = setting(
        DEFAULT_PROFILE_POSITIVE,
        choices=PROFILE_POSITIVE,
        doc="the hip direction of a positive profile torque: extension (tau_d = -profile, the paper's reading) or flexion"
        " (tau_d = +profile); see exo_protocol.torque_convention",
    )

    def validate(self) -> None:
        nyq = self.rate_hz / 2
        for key in ("angle_cutoff_hz", "velocity_cutoff_hz", "acceleration_cutoff_hz", "error_rate_cutoff_hz", "ndob_residual_cutoff_hz"):
            if getattr(self, key) >= nyq:
                raise ConfigError(key, f"expected a cutoff below the Nyquist frequency {nyq:g} Hz")


@dataclass(frozen=True)
class ActuatorSettings:
    """AK80-9 and the one torque limiter every command passes."""

    gear_ratio: float = setting(9.0, gt=0)
    torque_constant: float = setting(0.89, gt=0, doc="Kt, Nm/A: current i = u / (Kt N)")
    continuous_torque: float = setting(9.0, gt=0, doc="Nm")
    peak_torque: float = setting(15.0, gt=0, doc="Nm, software cap (motor peak 22 Nm)")
    peak_duration_s: float = setting(2.0, gt=0, doc="I^2t budget: seconds at peak from cold")
    rate_limit_nm_s: float = setting(600.0, gt=0, le=10_000, doc="Nm/s, max rise of |u| per second")
    release_rate_nm_s: float = setting(2000.0, gt=0, le=100_000, doc="Nm/s, max fall of |u| per second (faults use it)")
    max_temperature_c: float = setting(80.0, gt=0, le=150)

    def validate(self) -> None:
        if self.peak_torque < self.continuous_torque:
            raise ConfigError("peak_torque", f"expected >= continuous_torque ({self.continuous_torque})")


@dataclass(frozen=True)
class SafetySettings:
    """The supervisor's limits. :meth:`ExoConfig.validate` refuses combinations that would break
    the stated bound: zero torque within ``ZERO_TORQUE_BOUND_S`` of a fault."""

    reply_timeout_s: float = setting(0.010, gt=0, le=0.015, doc="s, a motor silent this long is a fault")
    command_link_timeout_s: float = setting(0.5, gt=0, le=10.0, doc="s, trial torque with no laptop for this long -> fallback")
    shutdown_ramp_s: float = setting(0.2, gt=0, le=2.0, doc="s, SIGTERM: ramp to zero over this time")
    max_joint_angle_rad: float = setting(1.6, gt=0, le=2.0, doc="rad, |hip angle| beyond this is a fault (2.0 rad = 115 deg)")
    max_joint_speed_rad_s: float = setting(
        20.0, gt=0, le=100.0, doc="rad/s, a reply implying a faster hip is implausible (a forged or broken reply): a fault"
    )
    frozen_joint_s: float = setting(
        2.0,
        gt=0,
        le=30.0,
        doc="s, one hip angle still while the other walks this long, while assisting: a fault (a silent motor's forged replies)",
    )
    fault_reset_plausible_s: float = setting(
        5.0,
        ge=0,
        le=600.0,
        doc="s, implausible motor replies stay a fault a reset cannot clear until the replies have been plausible this long",
    )
    max_tick_gap_s: float = setting(0.1, gt=0, le=1.0, doc="s, two ticks further apart than this (the loop stalled) are a fault")
    stall_test_signal: bool = setting(
        False, doc="commissioning: SIGUSR1 sends zero torque, then stalls the control loop 5 s, so that the watchdog restart can be seen"
    )


@dataclass(frozen=True)
class GaitSettings:
    """Cycle detection and the speed model ``v = A exp(K T) + B`` (paper eq. 24)."""

    speed_a: float = setting(7.2)
    speed_b: float = setting(0.2)
    speed_k: float = setting(-2.0, lt=0)
    hysteresis_rad: float = setting(0.04, ge=0)
    reference_time_constant_s: float = setting(2.0, gt=0, doc="reference angle = running mean of q")
    event_phase_pct: float = setting(25.0, ge=0, lt=100, doc="gait phase at the downward crossing")
    min_cycle_s: float = setting(0.6, gt=0)
    max_cycle_s: float = setting(2.5, gt=0)
    average_cycles: int = setting(4, ge=1, le=20, doc="cycle times averaged for the speed")
    change_threshold_pct: float = setting(6.0, gt=0, doc="a cycle this far from the mean restarts the average")
    right_phase_offset_pct: float | None = setting(None, ge=0, lt=100, doc="null: (a3 - a1) % as the paper")
    walking_gate: bool = setting(
        True, doc="assist only while walking is recognized (exo_daemon.gait.walking); false: whenever a phase is known, as the paper"
    )
    resume_strides: int = setting(3, ge=1, le=20, doc="recognized strides (both legs counted) before assistance resumes")
    resume_ramp_cycles: float = setting(1.0, gt=0, le=10, doc="cycle times over which assistance ramps in after a start")
    min_stride_range_rad: float = setting(0.2, ge=0, le=1.5, doc="rad, hip range (max - min) a recognized stride needs")
    stop_after_cycles: float = setting(
        0.9, gt=0.5, le=3, doc="cycle times without a gait event of either leg that are a stop (legs alternate: 0.5 is one step)"
    )
    still_velocity_rad_s: float = setting(0.25, ge=0, le=2, doc="rad/s, a hip slower than this is still")
    still_s: float = setting(0.3, gt=0, le=2, doc="s, both hips still this long is a stop (before the gait-event bound)")
    stop_fade_s: float = setting(0.15, gt=0, le=0.5, doc="s, assistance fades to zero over this after a stop is seen")
    stop_bound_s: float = setting(1.0, gt=0.2, le=3, doc="s, command zero at most this long after the last gait event")
    irregular_stride_pct: float = setting(
        15.0,
        gt=0,
        le=100,
        doc="a cycle this far (%) from the median of recent ones is irregular: kept out of the stride models, learning and stride speed",
    )
    phase_correction_cycles: float = setting(
        0.25, ge=0, le=1, doc="share of a cycle over which the phase's jump at a gait event is taken out (0: it jumps, as the paper)"
    )
    speed_estimator: str = setting(
        "cadence",
        choices=("cadence", "stride", "fused"),
        doc="cadence: eq. 24 on the averaged cycle time (paper); stride: exo_daemon.gait.speed; fused: exo_daemon.gait.speed_fusion",
    )
    speed_overrun: bool = setting(
        True,
        doc="cadence / stride: a cycle outlasting the estimate's cycle time brings the speed down while walked (exo_daemon.gait.overrun)",
    )
    speed_overrun_margin_pct: float = setting(
        3.0, ge=0, le=50, doc="%, the overrun takes over once the cycle walked so far is this much longer than the estimator's"
    )
    speed_overrun_recovery_mps2: float = setting(
        1.0, gt=0, le=50, doc="m/s^2, after the overrun lets go the speed rises back to the estimator's at most this fast"
    )
    fusion_bias_mps: float = setting(0.0, ge=-2, le=2, doc="m/s, fused speed model: w0 (exo_daemon.gait.speed_fusion)")
    fusion_cadence: float = setting(1.0, ge=-2, le=3, doc="fused speed model: weight of A exp(K T) + B")
    fusion_range_mps_rad: float = setting(0.0, ge=-20, le=20, doc="m/s per rad, fused speed model: weight of the hip's range")
    fusion_swing_m_rad: float = setting(0.0, ge=-5, le=5, doc="m/rad, fused speed model: weight of the peak flexion velocity (rad/s)")
    range_at_rest_rad: float = setting(0.44, ge=0, le=2, doc="rad, fused: the wearer's hip range r0 in range = r0 + r1 v")
    range_per_mps_rad: float = setting(0.3, ge=0, le=3, doc="rad per m/s, fused: r1 in range = r0 + r1 v (0: no consistency test)")
    fusion_consistency_mps: float = setting(
        0.25, ge=0, le=2, doc="m/s, fused: a cycle whose cadence and range speeds differ more is irregular (0: no test)"
    )
    speed_accel_mps2: float = setting(0.3, gt=0, le=5, doc="m/s^2 per sqrt(s), how quickly the fused estimate's rate of change may change")
    speed_obs_sd_mps: float = setting(0.05, gt=0, le=1, doc="m/s, standard deviation of one cycle's speed observation (fused)")
    slope_correction: bool = setting(
        True, doc="take the grade the mean hip angle shows out of the speed (every estimator; exo_daemon.gait.slope)"
    )
    hip_flat_mean_rad: float = setting(0.0, ge=-1, le=1, doc="rad, the wearer's mean hip angle over a cycle on flat ground")
    slope_mean_rad_per_grade: float = setting(
        1.2, ge=-5, le=5, doc="rad per unit grade, the mean hip angle's rise uphill (0: no slope seen)"
    )
    slope_speed_up: float = setting(2.5, ge=-10, le=10, doc="the flat model's fractional over-reading per unit grade uphill")
    slope_speed_down: float = setting(1.5, ge=-10, le=10, doc="the flat model's fractional over-reading per unit grade downhill")
    slope_cadence_up: float = setting(
        2.5, ge=-10, le=10, doc="cadence / stride: the paper's model's fractional over-reading per unit grade uphill"
    )
    slope_cadence_down: float = setting(
        1.5, ge=-10, le=10, doc="cadence / stride: the paper's model's fractional over-reading per unit grade downhill"
    )
    slope_strides: int = setting(3, ge=1, le=20, doc="cadence / stride: strides over which the mean hip angle's median gives the grade")


@dataclass(frozen=True)
class SimulationSettings:
    """The simulated exo (``motors.backend: simulated``, the default of every command)."""

    strap_stiffness: float = setting(200.0, gt=0, doc="Nm/rad")
    strap_damping: float = setting(1.0, ge=0, doc="Nm s/rad")
    stride_cv: float = setting(0.01, ge=0, le=0.2, doc="stride-time coefficient of variation")
    velocity_noise: float = setting(0.02, ge=0, doc="rad/s, motor velocity estimate noise")
    current_lag_s: float = setting(0.0005, ge=0, doc="current-loop time constant")
    ambient_c: float = setting(25.0)
    thermal_resistance: float = setting(2.0, gt=0, doc="K/W")
    thermal_capacity: float = setting(150.0, gt=0, doc="J/K")
    winding_resistance: float = setting(0.17, gt=0, doc="ohm")
    physics_substeps: int = setting(4, ge=1, le=50)
    motor_command_timeout_s: float = setting(0.1, gt=0, doc="the motor firmware's own CAN timeout")
    seed: int = setting(0, ge=0, le=MAX_SEED, doc="the simulation's generators (route layout, wearer variability)")
    route_m: float = setting(800.0, gt=0, doc="m, length of the outdoor route")
    walk: str = setting("treadmill", choices=("treadmill", "route"), doc="`exo daemon run` on the simulated exo: what the wearer walks")
    speed_mps: float = setting(1.0, gt=0, le=3.0, doc="m/s, the treadmill's speed for `exo daemon run` on the simulated exo")
    realtime_motors: str = setting(
        "process", choices=("process", "thread"), doc="real time: motors in a child process, or a thread on the virtual bus"
    )
    motors_poll_s: float = setting(
        0.0,
        ge=0,
        le=0.0005,
        doc="s, the motors' process polls the bus this often; 0 (default): it blocks (13 % of a core vs 23 % polling at 250 us)",
    )
    realtime_transport: str = setting(
        "datagram",
        choices=("datagram", "socketcand"),
        doc="motors in a process: can_frame datagrams on a Unix socket pair (as SocketCAN costs), or python-can's socketcand over TCP",
    )


#: Samples in one remote-stream batch, at most: about 70 KB of JSON, well within one message.
REMOTE_ROWS_PER_BATCH = 1000


@dataclass(frozen=True)
class NetworkSettings:
    """Zenoh. Embedded default: peer on loopback, no multicast scouting, no router needed.

    In the field, ``connect`` names the laptop's or a router's endpoint and ``lease_ms``
    is short enough that a dead Wi-Fi link is noticed quickly (zenoh's default is 10 s).
    """

    enabled: bool = setting(True)
    mode: str = setting("peer", choices=("peer", "client"))
    listen: list[str] = setting(["tcp/127.0.0.1:7447"])
    connect: list[str] = setting([])
    multicast_scouting: bool = setting(False)
    lease_ms: int = setting(3000, ge=500, le=60_000, doc="transport/link/tx/lease")
    zenoh_config: str | None = setting(None, doc="a zenoh JSON5 file merged first (TLS, auth)")
    telemetry_rate_hz: float = setting(30.0, gt=0, le=200, doc="batches per second")
    telemetry_every: int = setting(5, ge=1, le=1000, doc="one sample in telemetry per this many ticks")
    telemetry_queue: int = setting(4000, ge=10, le=1_000_000, doc="samples buffered; more are dropped")
    status_rate_hz: float = setting(5.0, gt=0, le=100)
    remote_rate_hz: float = setting(25.0, ge=0, le=200, doc="samples per second on the remote stream (remote/telemetry); 0: none")
    remote_batch_hz: float = setting(5.0, gt=0, le=50, doc="batches per second on the remote stream")
    recordings_folder: str | None = setting(
        None, doc="the on-exo recordings `exo recording fetch` may take (None: the folder of --record's file)"
    )
    record_every_run: bool = setting(
        False, doc="`exo daemon run` records each run into recordings_folder as <device_id>-<UTC start>.mcap, as --record would"
    )
    recordings_keep_mb: float | None = setting(
        4000.0,
        gt=0,
        le=1e6,
        doc="MB: a run's start removes this exo's oldest run recordings beyond it (record_every_run); null: none removed",
    )
    recordings_min_free_mb: float = setting(
        1000.0,
        ge=0,
        le=1e6,
        doc="MB: a run's start also removes this exo's oldest run recordings until the disk has this much free (0: no floor)",
    )
    on_laptop_lost: str = setting("table", choices=("table", "off"), doc="when the laptop vanishes during a trial")
    session_lease_s: float = setting(10.0, ge=1.0, le=300.0, doc="s a session's lease lasts unless its holder renews it")

    def validate(self) -> None:
        for key in ("listen", "connect"):
            for i, e in enumerate(getattr(self, key)):
                why = endpoint_problem(e)
                if why:
                    raise ConfigError(f"{key}[{i}]", why)
        if self.remote_batch_hz > self.telemetry_rate_hz:
            why = f"at most telemetry_rate_hz ({self.telemetry_rate_hz:g}): a batch leaves with a full one, got {self.remote_batch_hz:g}"
            raise ConfigError("remote_batch_hz", why)
        if self.remote_rate_hz / self.remote_batch_hz > REMOTE_ROWS_PER_BATCH:
            raise ConfigError(
                "remote_batch_hz",
                f"remote_rate_hz / remote_batch_hz is at most {REMOTE_ROWS_PER_BATCH} samples a batch (a batch must fit one message), "
                f"got {self.remote_rate_hz:g} / {self.remote_batch_hz:g}",
            )
        folder = self.recordings_folder
        if folder is not None and (not folder.strip() or not folder.isprintable()):
            raise ConfigError("recordings_folder", f"expected a folder's path (or null: the folder of --record's file), got {folder!r}")
        if folder is not None and not os.path.isabs(folder):  # the daemon under systemd runs in /
            raise ConfigError("recordings_folder", f"expected an absolute path (from /), got {folder!r}")
        if self.record_every_run and folder is None:
            raise ConfigError("record_every_run", "needs network.recordings_folder: the folder each run is recorded into")
        if self.record_every_run and not self.enabled:
            raise ConfigError("record_every_run", "records what the Zenoh node publishes: it needs network.enabled: true")


#: s, the stated bound: torque is zero this soon after any fault (README, "Safety").
ZERO_TORQUE_BOUND_S = 0.020


def zero_torque_time_s(cfg: ExoConfig) -> float:
    """The worst time (s) from a motor falling silent to zero torque: the reply timeout, one
    tick to see it, then the limiter's release from peak torque."""
    return cfg.safety.reply_timeout_s + 1.0 / cfg.control.rate_hz + cfg.actuator.peak_torque / cfg.actuator.release_rate_nm_s


@dataclass(frozen=True)
class ExoConfig:
    device_id: str = setting("exo1")
    motors: MotorSettings = setting(MotorSettings())
    can: CanSettings = setting(CanSettings())
    dynamics: DynamicsSettings = setting(DynamicsSettings())
    control: ControlSettings = setting(ControlSettings())
    actuator: ActuatorSettings = setting(ActuatorSettings())
    safety: SafetySettings = setting(SafetySettings())
    gait: GaitSettings = setting(GaitSettings())
    simulation: SimulationSettings = setting(SimulationSettings())
    safe_bounds: SafeBounds = setting(SafeBounds())
    network: NetworkSettings = setting(NetworkSettings())

    def validate(self) -> None:
        if self.actuator.peak_torque > self.can.t_max:
            raise ConfigError("actuator.peak_torque", f"expected <= can.t_max ({self.can.t_max} Nm)")
        worst = zero_torque_time_s(self)
        if worst > ZERO_TORQUE_BOUND_S:
            raise ConfigError(
                "actuator.release_rate_nm_s",
                f"torque would reach zero {1e3 * worst:.1f} ms after a fault (reply timeout {1e3 * self.safety.reply_timeout_s:g} ms"
                f" + one tick + peak {self.actuator.peak_torque:g} Nm / release rate {self.actuator.release_rate_nm_s:g} Nm/s),"
                f" beyond the stated {1e3 * ZERO_TORQUE_BOUND_S:g} ms: raise the release rate or lower the timeout or peak",
            )
        if why := device_id_problem(self.device_id):  # a longer one could name no status (wire.MAX_ID)
            raise ConfigError("device_id", why)
        if self.network.record_every_run and not RECORDING_NAME.fullmatch(f"{self.device_id}-20261224T000000Z.mcap"):
            raise ConfigError("network.record_every_run", f"its files are named after device_id, and {self.device_id!r} cannot begin "
                              "a recording's name `exo recording fetch` takes (an ASCII letter or digit first, then . _ -)")  # fmt: skip


@dataclass(frozen=True)
class ProfileTableFile:
    """``profiles.yaml``: the default table, one table per wearer, and whose table assists."""

    profiles: list[TableRow] = setting([], max_len=32, doc="the default table: no wearer selected, or one without a table")
    wearers: dict[str, list[TableRow]] = setting({}, max_len=MAX_WEARERS, doc="wearer -> that wearer's table")
    selected: str = setting("", max_len=64, doc="the wearer whose table assists ('' the default table)")

    def validate(self) -> None:
        from exo_protocol.wire import MAX_TABLE_ROWS, wearer_key, wearer_problem

        seen: dict[str, str] = {}
        for name in self.wearers:
            why = wearer_problem(name) or ("'' is the default table's name" if not name else None)
            if why:
                raise ConfigError(f"wearers.{name}", why)
            if len(self.wearers[name]) > MAX_TABLE_ROWS:
                raise ConfigError(f"wearers.{name}", f"expected at most {MAX_TABLE_ROWS} rows")
            other = seen.setdefault(wearer_key(name), name)
            if other != name:
                raise ConfigError(f"wearers.{name}", f"the same wearer as {other!r} (names are compared in Unicode NFC, ignoring case)")
        if self.selected and wearer_key(self.selected) not in seen:
            raise ConfigError("selected", f"no table for wearer {self.selected!r} in this file")


def load_exo_config(path: str | Path | None = None) -> ExoConfig:
    """``exo.yaml`` (default: the config folder's), which must name every key of every section:
    the defaults are in the shipped file, so a file cut short or empty is a ``ConfigError``
    naming the key missing, never a config of silent defaults."""
    return load_yaml(ExoConfig, path or config_file("exo.yaml"), complete=True)


def build_exo_config(data: Mapping[str, Any]) -> ExoConfig:
    return build(ExoConfig, data)

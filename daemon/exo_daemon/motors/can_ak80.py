"""AK80-9 actuators over CAN in MIT ("motor") mode: the codec and a driver over any python-can Bus.

Frames (1 Mbit/s, standard 11-bit ids):

* command, to id = motor id, 8 bytes:
  ``[p15-8][p7-0][v11-4][v3-0|kp11-8][kp7-0][kd11-4][kd3-0|t11-8][t7-0]``, position 16 bit,
  velocity, Kp, Kd and torque 12 bit, each ``u = floor((x - min) (2^bits - 1) / (max - min))``
  after clamping ``x`` to [min, max] (Ben Katz's motorcontrol firmware truncates the same
  way, so a zero command is ``7F FF 7F F0 00 00 07 FF``);
* reply, to the master id, 6 or 8 bytes:
  ``[motor id][p15-8][p7-0][v11-4][v3-0|t11-8][t7-0][temperature][error]``;
* special frames ``FF x7`` then ``FC`` enter motor mode, ``FD`` exit, ``FE`` set zero.

Units: position rad, velocity rad/s, torque Nm at the output (after the 9:1 gear),
temperature degC. Limits differ by firmware, so they are a :class:`MotorLimits` from config.

The driver sends torque with the motor's own Kp = Kd = 0 (the PD runs on the host), never
through ``send_periodic`` (a hung process would keep the kernel sending the last torque),
skips error frames, tells the two motors' replies apart by byte 0, and reports stale
replies and bus errors to the safety supervisor rather than raising into the control loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import can

from exo_daemon.motors.reply_plausibility import ReplyCheck

ENTER_MOTOR_MODE = bytes([0xFF] * 7 + [0xFC])
EXIT_MOTOR_MODE = bytes([0xFF] * 7 + [0xFD])
SET_ZERO = bytes([0xFF] * 7 + [0xFE])
SPECIAL_FRAMES = {ENTER_MOTOR_MODE: "enter", EXIT_MOTOR_MODE: "exit", SET_ZERO: "zero"}

ERROR_CODES = {
    0: "ok",
    1: "over-temperature",
    2: "over-current",
    3: "over-voltage",
    4: "under-voltage",
    5: "encoder fault",
    6: "phase imbalance",
}


class AK80Error(Exception):
    """Base of the driver's exceptions."""


class FrameDecodeError(AK80Error, ValueError):
    """A frame is not a valid AK80-9 frame (wrong length, special frame, unknown id)."""


@dataclass(frozen=True)
class MotorLimits:
    """Field ranges of the MIT protocol (firmware dependent; from ``exo.yaml``)."""

    p_max: float = 12.5  # rad
    v_max: float = 50.0  # rad/s
    t_max: float = 18.0  # Nm
    kp_max: float = 500.0  # Nm/rad
    kd_max: float = 5.0  # Nm s/rad


def float_to_uint(x: float, lo: float, hi: float, bits: int) -> int:
    """Clamp ``x`` to [lo, hi] and map it to an unsigned ``bits``-bit integer (truncating)."""
    if x != x:  # NaN never reaches the wire as a number: it is refused
        raise ValueError("cannot encode NaN")
    x = min(max(float(x), lo), hi)
    return int((x - lo) * ((1 << bits) - 1) / (hi - lo))


def uint_to_float(u: int, lo: float, hi: float, bits: int) -> float:
    return lo + u * (hi - lo) / ((1 << bits) - 1)


def pack_mit_command(p: float, v: float, kp: float, kd: float, t: float, limits: MotorLimits) -> bytes:
    """The 8-byte MIT-mode command (values are clamped to the limits)."""
    pi = float_to_uint(p, -limits.p_max, limits.p_max, 16)
    vi = float_to_uint(v, -limits.v_max, limits.v_max, 12)
    kpi = float_to_uint(kp, 0.0, limits.kp_max, 12)
    kdi = float_to_uint(kd, 0.0, limits.kd_max, 12)
    ti = float_to_uint(t, -limits.t_max, limits.t_max, 12)
    return bytes(
        [
            pi >> 8,
            pi & 0xFF,
            vi >> 4,
            ((vi & 0xF) << 4) | (kpi >> 8),
            kpi & 0xFF,
            kdi >> 4,
            ((kdi & 0xF) << 4) | (ti >> 8),
            ti & 0xFF,
        ]
    )


def unpack_mit_command(data: bytes, limits: MotorLimits) -> tuple[float, float, float, float, float]:
    """Inverse of :func:`pack_mit_command`: ``(p, v, kp, kd, t)`` (used by the emulator)."""
    if len(data) != 8:
        raise FrameDecodeError(f"an MIT command has 8 bytes, got {len(data)}")
    if bytes(data) in SPECIAL_FRAMES:
        raise FrameDecodeError(f"special frame ({SPECIAL_FRAMES[bytes(data)]}), not a command")
    pi = (data[0] << 8) | data[1]
    vi = (data[2] << 4) | (data[3] >> 4)
    kpi = ((data[3] & 0xF) << 8) | data[4]
    kdi = (data[5] << 4) | (data[6] >> 4)
    ti = ((data[6] & 0xF) << 8) | data[7]
    return (
        uint_to_float(pi, -limits.p_max, limits.p_max, 16),
        uint_to_float(vi, -limits.v_max, limits.v_max, 12),
        uint_to_float(kpi, 0.0, limits.kp_max, 12),
        uint_to_float(kdi, 0.0, limits.kd_max, 12),
        uint_to_float(ti, -limits.t_max, limits.t_max, 12),
    )


@dataclass(frozen=True)
class MotorReply:
    motor_id: int
    position: float  # rad
    velocity: float  # rad/s
    torque: float  # Nm
    temperature: float  # degC (NaN on 6-byte firmware)
    error: int  # see ERROR_CODES (0 on 6-byte firmware)


def pack_mit_reply(motor_id: int, p: float, v: float, t: float, temperature: float, error: int, limits: MotorLimits) -> bytes:
    """The 8-byte reply a motor sends to the master (used by the emulator)."""
    pi = float_to_uint(p, -limits.p_max, limits.p_max, 16)
    vi = float_to_uint(v, -limits.v_max, limits.v_max, 12)
    ti = float_to_uint(t, -limits.t_max, limits.t_max, 12)
    temp = min(max(int(round(temperature)), 0), 255)
    return bytes([motor_id & 0xFF, pi >> 8, pi & 0xFF, vi >> 4, ((vi & 0xF) << 4) | (ti >> 8), ti & 0xFF, temp, error & 0xFF])


def unpack_mit_reply(data: bytes, limits: MotorLimits) -> MotorReply:
    """Decode a 6- or 8-byte reply; raise :class:`FrameDecodeError` on any other length."""
    if len(data) not in (6, 8):
        raise FrameDecodeError(f"a reply has 6 or 8 bytes, got {len(data)}")
    pi = (data[1] << 8) | data[2]
    vi = (data[3] << 4) | (data[4] >> 4)
    ti = ((data[4] & 0xF) << 8) | data[5]
    return MotorReply(
        motor_id=data[0],
        position=uint_to_float(pi, -limits.p_max, limits.p_max, 16),
        velocity=uint_to_float(vi, -limits.v_max, limits.v_max, 12),
        torque=uint_to_float(ti, -limits.t_max, limits.t_max, 12),
        temperature=float(data[6]) if len(data) == 8 else float("nan"),
        error=data[7] if len(data) == 8 else 0,
    )


@dataclass
class MotorStatus:
    """What the driver knows of one motor."""

    motor_id: int
    last: MotorReply | None = None
    last_time: float = float("-inf")  # clock time of the last reply, s
    replies: int = 0
    check: ReplyCheck | None = None  # plausibility of the replies (None: not checked)
    anomaly: str = ""  # why its latest implausible reply was
    anomaly_time: float = float("-inf")  # clock time of that reply, s


@dataclass
class BusHealth:
    send_errors: int = 0
    consecutive_send_errors: int = 0
    error_frames: int = 0
    foreign_frames: int = 0
    bad_frames: int = 0
    recv_errors: int = 0
    malformed_frames: int = 0  # what the interface received that is no CAN frame (:class:`exo_daemon.motors.socketcand.SocketcandBus`)
    last_malformed: str = ""
    last_error: str = ""
    frames_sent: int = 0
    frames_received: int = 0


class AK80Driver:
    """Two (or more) AK80-9 motors on one python-can bus, addressed by leg name."""

    def __init__(
        self,
        bus: can.BusABC,
        motor_ids: dict[str, int],
        limits: MotorLimits,
        master_id: int = 0,
        max_speed_rad_s: float | None = None,
        frame_times: bool = False,
        directions: dict[str, int] | None = None,
    ) -> None:
        """``max_speed_rad_s``: the joint's top speed, for the replies' plausibility (None: unchecked);
        ``frame_times``: judge the replies by the bus's receive times (wall clock, real time only);
        ``directions``: per leg +1 (the motor turns with the hip's flexion) or -1 (mounted
        mirrored): its replies' angle, speed and torque, and the torque sent, are multiplied by
        it, so everything above the driver is in the joint's flexion-positive convention."""
        if len(set(motor_ids.values())) != len(motor_ids):
            raise ValueError(f"motor ids must be distinct, got {motor_ids}")
        self.bus = bus
        self.limits = limits
        self.master_id = master_id
        self.motor_ids = dict(motor_ids)
        self._leg_of = {mid: leg for leg, mid in motor_ids.items()}
        self.status = {
            leg: MotorStatus(mid, check=None if max_speed_rad_s is None else ReplyCheck(max_speed_rad_s)) for leg, mid in motor_ids.items()
        }
        self.health = BusHealth()
        self.frame_times = frame_times
        self.directions = {leg: 1 for leg in motor_ids} | (directions or {})
        if set(self.directions) != set(motor_ids) or any(d not in (1, -1) for d in self.directions.values()):
            raise ValueError(f"directions must be +1 or -1 for each of {sorted(motor_ids)}, got {directions}")

    def _send(self, arbitration_id: int, data: bytes) -> bool:
        leg = self._leg_of.get(arbitration_id)
        if leg is not None and (check := self.status[leg].check) is not None:
            check.command_sent()  # each frame to a motor earns one reply
        try:
            self.bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False), timeout=0.001)
        except (can.CanError, OSError) as err:  # bus-off, full tx queue, interface or link down
            self.health.send_errors += 1
            self.health.consecutive_send_errors += 1
            self.health.last_error = f"{type(err).__name__}: {err}"
            return False
        self.health.consecutive_send_errors = 0
        self.health.frames_sent += 1
        return True

    def enter_motor_mode(self) -> None:
        for mid in self.motor_ids.values():
            self._send(mid, ENTER_MOTOR_MODE)

    def exit_motor_mode(self) -> None:
        for mid in self.motor_ids.values():
            self._send(mid, EXIT_MOTOR_MODE)

    def set_zero(self) -> None:
        """Make the present position zero. The motor is silent for about 1 s afterwards."""
        for mid in self.motor_ids.values():
            self._send(mid, SET_ZERO)

    def send_torque(self, leg: str, torque_nm: float) -> bool:
        """Command output torque (Nm) with the motor's Kp = Kd = 0. False if the send failed."""
        t = torque_nm * self.directions[leg]
        return self._send(self.motor_ids[leg], pack_mit_command(0.0, 0.0, 0.0, 0.0, t, self.limits))

    def anomalies(self, now: float, hold_s: float = 0.0) -> dict[str, tuple[str, float]]:
        """Each leg whose latest implausible reply came at most ``hold_s`` s before ``now``:
        why, and how long ago (s) (see :mod:`exo_daemon.motors.reply_plausibility`)."""
        out = {}
        for leg, st in self.status.items():
            age = now - st.anomaly_time
            if st.anomaly and age <= hold_s:
                out[leg] = (st.anomaly, age)
        return out

    def poll(self, now: float, max_frames: int = 64) -> int:
        """Read every pending frame without blocking; return how many replies were decoded."""
        n = 0
        for _ in range(max_frames):
            try:
                msg = self.bus.recv(timeout=0.0)
            except (can.CanError, OSError) as err:  # interface down: the replies go stale, the supervisor acts
                self.health.recv_errors += 1
                self.health.last_error = f"{type(err).__name__}: {err}"
                break
            if msg is None:
                break
            self.health.frames_received += 1
            if msg.is_error_frame:
                self.health.error_frames += 1
                continue
            if msg.arbitration_id != self.master_id or msg.is_remote_frame:
                self.health.foreign_frames += 1
                continue
            try:
                reply = unpack_mit_reply(bytes(msg.data), self.limits)
            except FrameDecodeError:
                self.health.bad_frames += 1
                continue
            leg = self._leg_of.get(reply.motor_id)
            if leg is None:
                self.health.foreign_frames += 1
                continue
            if self.directions[leg] == -1:  # a mirrored motor: its shaft's convention into the joint's
                reply = MotorReply(reply.motor_id, -reply.position, -reply.velocity, -reply.torque, reply.temperature, reply.error)
            st = self.status[leg]
            st.last, st.last_time, st.replies = reply, now, st.replies + 1
            if st.check is not None:
                why = st.check.reply(msg.timestamp if self.frame_times and msg.timestamp else now, reply.position, reply.velocity)
                if why is not None:
                    st.anomaly, st.anomaly_time = why, now
            n += 1
        garbled = getattr(self.bus, "malformed_frames", 0)  # counted by the bus itself, never raised
        if garbled != self.health.malformed_frames:
            self.health.malformed_frames, self.health.last_malformed = garbled, str(getattr(self.bus, "last_malformed", ""))
        return n

    def reply_age(self, leg: str, now: float) -> float:
        """Seconds since the last reply of ``leg`` (inf if none yet)."""
        return now - self.status[leg].last_time

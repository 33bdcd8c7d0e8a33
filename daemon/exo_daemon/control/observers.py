"""Per-tick samples, the annotators that complete them and the observers that receive them,
none of which may block the tick."""

from __future__ import annotations

import queue
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True)
class LegSample:
    """One leg's tick, every angle and torque in the joint convention (flexion +): ``tau * qd``
    (W) is the power the exo puts into the hip (:mod:`exo_protocol.torque_convention`)."""

    q: float  # rad, joint angle (flexion +)
    qd: float  # rad/s
    tau_d: float  # Nm, desired interaction torque: the profile through control.profile_positive
    tau_hat: float  # Nm, NDOB estimate
    u: float  # Nm, motor torque command (after the limiter)
    current: float  # A, u / (Kt N)
    temperature: float  # degC
    tau_true: float | None = None  # Nm, true interaction torque from an annotator (the simulated plant's); None without one


@dataclass(frozen=True)
class TickSample:
    t: float  # s, loop clock
    state: str  # off / assist / fault
    phase: float | None  # %, left leg
    cycle_time: float | None  # s
    speed: float | None  # m/s, estimate
    legs: dict[str, LegSample]
    faults: tuple[str, ...] = ()  # one text per kind of fault (the latest, with its count)
    fault_kinds: tuple[str, ...] = ()  # the kind of each of ``faults`` (the check that found it)
    profile_mode: str = "off"
    compute_s: float = 0.0  # s, this tick's compute time
    speed_true: float | None = None  # m/s, true walking speed from an annotator (the simulated wearer's); None without one
    stopping: bool = False  # the shutdown ramp is under way
    gait_event: bool = False  # a leg's gait event fell on this tick
    walking: str = ""  # the walking gate: standing / starting / walking / stopping (exo_daemon.gait.walking)
    assist_share: float = 1.0  # 0-1, the gate's share of assistance in this tick's commands


class SampleAnnotator(Protocol):
    """Completes each tick's sample with what the loop cannot measure (a reference the motors'
    backend has: the simulated exo's true interaction torque and walking speed), before any
    observer sees it. ``annotate`` runs inside the control tick: it must return at once."""

    def annotate(self, sample: TickSample) -> TickSample: ...


class Observer(Protocol):
    """Receives every tick's sample. ``offer`` runs inside the control tick: it must return
    at once (hand the sample to a bounded queue, keep a counter) and never block."""

    def offer(self, sample: TickSample) -> None: ...


class Recorder:
    """Keeps the last ``maxlen`` samples (all, if None). For benchmarks and tests."""

    def __init__(self, maxlen: int | None = None) -> None:
        self.samples: deque[TickSample] = deque(maxlen=maxlen)

    def offer(self, sample: TickSample) -> None:
        self.samples.append(sample)


class QueueObserver:
    """A bounded queue between the loop and another thread; drops when full, counts drops."""

    def __init__(self, maxsize: int = 2000) -> None:
        self.queue: queue.Queue[TickSample] = queue.Queue(maxsize=maxsize)
        self.dropped = 0

    def offer(self, sample: TickSample) -> None:
        try:
            self.queue.put_nowait(sample)
        except queue.Full:
            self.dropped += 1

    def drain(self, max_items: int = 10_000) -> list[TickSample]:
        out = []
        for _ in range(max_items):
            try:
                out.append(self.queue.get_nowait())
            except queue.Empty:
                break
        return out


class StopAfterDistance:
    """Stops a run once ``distance()`` (m, the simulated wearer's) reaches ``metres`` (an observer)."""

    def __init__(self, distance: Callable[[], float], request_stop: Callable[[], None], metres: float) -> None:
        self.distance, self.request_stop, self.metres = distance, request_stop, metres
        self._requested = False

    def offer(self, _sample: TickSample) -> None:
        if not self._requested and self.distance() >= self.metres:
            self._requested = True
            self.request_stop()

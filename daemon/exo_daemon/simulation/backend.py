"""What only the simulated exo knows, as a sample annotator: the true interaction torque and the
true walking speed reach the samples through :class:`SimulationTruth`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from exo_daemon.control.observers import TickSample


class SimulationTruth:
    """Completes each sample with the simulation's truth: ``tau_true`` per leg (Nm, the
    strap's interaction torque on the thigh, flexion +) and ``speed_true`` (m/s, the simulated
    wearer's walking speed), as the plant stands when the tick publishes.

    ``truth()`` returns ``{"tau_int": {"left": Nm, "right": Nm}, "speed": m/s}``. The copy of
    the sample costs about 15 us per tick, after the tick's commands are sent.
    """

    def __init__(self, truth: Callable[[], dict]) -> None:
        self.truth = truth

    def annotate(self, sample: TickSample) -> TickSample:
        t = self.truth()
        tau = t["tau_int"]
        legs = {leg: replace(s, tau_true=tau[leg]) for leg, s in sample.legs.items()}
        return replace(sample, legs=legs, speed_true=t["speed"])

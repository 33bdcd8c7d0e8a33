"""The interaction torque the wearer felt during a trial, from the daemon's telemetry."""

from __future__ import annotations

import logging
import threading

import numpy as np

from exo_pbbo.wearers import PHASE_GRID
from exo_protocol import wire
from exo_protocol.torque_convention import joint_sign

log = logging.getLogger("exo.session")


class FeltTorque:
    """Collects the interaction torque the wearer felt (left leg) against gait phase, in the
    profile's convention (Nm, + as the daemon's ``control.profile_positive``, which each
    telemetry batch names), so it compares with profile curves."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._rows: list[tuple[float, float]] = []
        self.recording = False
        self._warned = False

    def start(self) -> None:
        with self._lock:
            self._rows, self.recording = [], True

    def stop(self) -> np.ndarray:
        """The felt curve on :data:`exo_pbbo.wearers.PHASE_GRID` (Nm), averaged per 1 % bin."""
        with self._lock:
            self.recording = False
            rows = np.array(self._rows) if self._rows else np.zeros((0, 2))
        curve = np.zeros(len(PHASE_GRID))
        if len(rows):
            bins = np.clip(np.round(rows[:, 0]).astype(int), 0, 100)
            sums = np.bincount(bins, weights=rows[:, 1], minlength=101)
            counts = np.bincount(bins, minlength=101)
            seen = counts > 0
            curve[seen] = sums[seen] / counts[seen]
            if (~seen).any() and seen.any():
                curve[~seen] = np.interp(PHASE_GRID[~seen], PHASE_GRID[seen], curve[seen], period=100.0)
        return curve

    def on_telemetry(self, msg: wire.Telemetry) -> None:
        if not self.recording:
            return
        cols = {c: i for i, c in enumerate(msg.columns)}
        try:
            ip, itrue, ihat = cols["phase"], cols["tau_true_l"], cols["tau_hat_l"]
        except KeyError as err:  # a daemon that sends other columns: nothing to record from it
            if not self._warned:
                log.warning("telemetry without column %s: the felt torque is not recorded", err)
                self._warned = True
            return
        sign = joint_sign(msg.profile_positive)  # joint torque (flexion +) -> the profile's convention
        with self._lock:
            for r in msg.rows:
                tau = r[itrue] if r[itrue] is not None else r[ihat]  # truth in simulation, else the NDOB estimate
                ph = r[ip]
                if ph is not None and tau is not None:
                    self._rows.append((ph, sign * tau))

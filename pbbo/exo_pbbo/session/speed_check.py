"""Is the wearer walking at the session's speed? The daemon's speed estimate, stride by stride."""

from __future__ import annotations


class SpeedCheck:
    """A session runs at one speed: a treadmill set to another is a reason to pause.

    The daemon's estimate ``v`` is in range while ``|v - v_session| <= margin_mps`` (m/s).
    ``strides`` new strides in a row out of range pause the session; it goes on once
    :attr:`RESUME_STRIDES` in a row are back in range.
    """

    RESUME_STRIDES = 2

    def __init__(self, margin_mps: float, strides: int) -> None:
        self.margin_mps, self.strides = margin_mps, strides
        self._off = 0  # strides in a row out of range

    def in_range(self, speed_mps: float | None, target_mps: float) -> bool:
        """``speed_mps`` (None: no estimate yet, not in range) within the margin of ``target_mps``."""
        return speed_mps is not None and abs(speed_mps - target_mps) <= self.margin_mps

    def off_speed(self, speed_mps: float | None, target_mps: float) -> str | None:
        """Call once per new stride of a trial: why to pause, once ``strides`` strides in a row were
        out of range (then counting starts again), else None. No estimate is not out of range."""
        if speed_mps is None or self.in_range(speed_mps, target_mps):
            self._off = 0
            return None
        self._off += 1
        if self._off < self.strides:
            return None
        self._off = 0
        return (
            f"the daemon measures {speed_mps:.2f} m/s but this session is at {target_mps:.2f} m/s (more than"
            f" {self.margin_mps:g} m/s off for {self.strides} strides): set the treadmill to {target_mps:.2f} m/s;"
            " the session goes on by itself once the speed is right"
        )

"""What this daemon accepts of a profile, on top of what is always true of one.

A :class:`exo_protocol.profile.Profile` is finite with knots that never cross wherever it
comes from. This exo also refuses a profile outside its safe bounds (``exo.yaml``'s
``safe_bounds``) or one whose torque reaches beyond its limiter's peak (``actuator.peak_torque``):
:meth:`ProfileLimits.admit` applies both, once, where a profile enters the daemon (the
``apply`` handler, a profile table as it is made, ``exo daemon sim --trial``), and returns
an :data:`Admitted` profile, the only kind the active profile takes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NewType

from exo_protocol import wire
from exo_protocol.profile import Profile
from exo_protocol.safe_bounds import SafeBounds

#: A profile this daemon's limits admitted. Interpolating two admitted profiles admits the
#: result: the bounds are a box and the torque limit a symmetric interval, both convex.
Admitted = NewType("Admitted", Profile)


class ProfileRefused(wire.Refused):
    """A profile outside this exo's limits (code ``out_of_bounds``); ``str()`` says which numbers."""

    def __init__(self, message: str) -> None:
        super().__init__(wire.Code.OUT_OF_BOUNDS, message)


@dataclass(frozen=True)
class ProfileLimits:
    """This exo's limits of a profile: inside ``bounds`` (a in %, b in Nm) and, unless None, no
    ``|b|`` beyond ``peak_torque_nm`` (Nm, the torque limiter's peak)."""

    bounds: SafeBounds
    peak_torque_nm: float | None = None

    def problems(self, profile: Profile) -> list[str]:
        """Each number of ``profile`` beyond these limits, in words (empty: admitted)."""
        out = self.bounds.violations(profile)
        if self.peak_torque_nm is not None:
            peak = self.peak_torque_nm
            over = [(n, v) for n, v in zip(("b1", "b2", "b3"), profile.torques()) if abs(v) > peak]
            out += [f"{n}={v:g} Nm beyond the daemon's torque limit {peak:g} Nm" for n, v in over]
        return out

    def admit(self, profile: Profile, what: str = "profile") -> Admitted:
        """``profile`` as one this daemon may assist with; :class:`ProfileRefused` saying why not."""
        why = self.problems(profile)
        if why:
            raise ProfileRefused(f"{what} refused: {'; '.join(why)}")
        return Admitted(profile)

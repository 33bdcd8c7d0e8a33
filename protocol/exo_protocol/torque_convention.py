"""Which way a positive profile torque turns the hip, and the one mapping into the joint convention.

Two sign conventions meet here:

* the **profile convention** (:mod:`exo_protocol.profile_curve`, the parameters ``b1, b2, b3``,
  the optimizer, the simulated wearers' ideals, every profile plot): the paper's curve, whose
  maximum ``(a1, b1)`` falls early in stance and minimum ``(a3, b3)`` late in stance and early
  swing. Fitted to the biological hip moment (Camargo et al.), that curve is extension-positive:
  the hip moment is an extension moment in early stance and a flexion moment around toe-off;
* the **joint convention** of the daemon and everything it measures or commands: ``q`` (rad),
  ``qd`` (rad/s), ``tau_d``, ``tau_hat``, ``u``, ``tau_true`` (Nm) are all positive in hip
  flexion (the thigh forward), so that ``tau * qd`` (W) is the power the exo puts into the hip.

``control.profile_positive`` in ``exo.yaml`` says which joint direction a positive profile
torque is: ``extension`` (the default, the paper's reading) or ``flexion``. The joint torque is
``sign * profile`` with :func:`joint_sign`; as the sign is +1 or -1, the same product maps a
joint torque back into the profile convention (:func:`to_profile`).
"""

from __future__ import annotations

from typing import overload

import numpy as np
from numpy.typing import NDArray

#: the values of ``control.profile_positive`` (first: the default)
PROFILE_POSITIVE: tuple[str, ...] = ("extension", "flexion")
DEFAULT_PROFILE_POSITIVE = PROFILE_POSITIVE[0]


def joint_sign(profile_positive: str) -> float:
    """+1.0 when a positive profile torque is a flexion torque, -1.0 when it is an extension torque.

    ``ValueError`` naming the expected values for anything else.
    """
    if profile_positive == "extension":
        return -1.0
    if profile_positive == "flexion":
        return 1.0
    raise ValueError(f"profile_positive: expected one of {', '.join(PROFILE_POSITIVE)}, got {profile_positive!r}")


@overload
def to_joint(profile_nm: float, profile_positive: str) -> float: ...
@overload
def to_joint(profile_nm: NDArray[np.float64], profile_positive: str) -> NDArray[np.float64]: ...
def to_joint(profile_nm: float | NDArray[np.float64], profile_positive: str) -> float | NDArray[np.float64]:
    """A profile torque (Nm, the profile's convention) as a joint torque (Nm, flexion +)."""
    return joint_sign(profile_positive) * profile_nm


@overload
def to_profile(joint_nm: float, profile_positive: str) -> float: ...
@overload
def to_profile(joint_nm: NDArray[np.float64], profile_positive: str) -> NDArray[np.float64]: ...
def to_profile(joint_nm: float | NDArray[np.float64], profile_positive: str) -> float | NDArray[np.float64]:
    """A joint torque (Nm, flexion +) in the profile's convention (Nm, + as ``profile_positive``)."""
    return joint_sign(profile_positive) * joint_nm

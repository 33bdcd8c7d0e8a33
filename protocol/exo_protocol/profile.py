"""The assistance profile and the profile-table row: one checked type each, from the wire to the loop.

A :class:`Profile` is what is always true of six profile parameters (finite, knots strictly
increasing, so that its curve exists); it is checked once, when it is made, by the one
validation engine (:mod:`exo_protocol.schema`), and an instance is never invalid. What a
particular exo accepts on top of that (its safe bounds, its torque limit) is the daemon's
rule, applied where a profile enters it (:mod:`exo_daemon.control.profile_limits`).

On the wire and in ``profiles.yaml`` a profile is the list ``[a1, b1, a2, b2, a3, b3]``
and a row ``{speed_mps: ..., params: [...]}``.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any, overload

import numpy as np

from exo_protocol import schema
from exo_protocol.schema import SchemaError, field

#: m/s, the walking speeds a profile table may hold a row for.
MIN_TABLE_SPEED_MPS, MAX_TABLE_SPEED_MPS = 0.1, 2.5


@dataclass(frozen=True)
class Profile(schema.Value, Sequence[float], as_list=True):
    """Three knots of the desired interaction torque over one gait cycle (paper eq. m.3): the
    curve runs through ``(0, 0), (a1, b1), (a2, b2), (a3, b3), (100, 0)``.

    ``a`` in % of the gait cycle (0 = the gait event, heel strike), ``b`` in Nm of interaction
    torque in the profile's convention: positive is the paper's early-stance hip moment, an
    extension torque by default (``control.profile_positive``; the daemon maps it into its
    flexion-positive joint convention once, :mod:`exo_protocol.torque_convention`).
    ``(a1, b1)`` is the maximum, ``(a3, b3)`` the minimum, ``(a2, b2)`` the inflection between
    them. ``SchemaError`` (a ``ValueError``) naming the field unless every number is finite and
    ``0 < a1 < a2 < a3 < 100``. Iterates as the parameter vector ``x = [a1, b1, a2, b2, a3, b3]``.
    """

    a1: float = field(doc="%, time of the maximum")
    b1: float = field(doc="Nm, the maximum (early stance: extension by default)")
    a2: float = field(doc="%, time of the inflection")
    b2: float = field(doc="Nm, torque at the inflection")
    a3: float = field(doc="%, time of the minimum")
    b3: float = field(doc="Nm, the minimum (late stance, swing: flexion by default)")

    def validate(self) -> None:
        for name, low, a in (("a1", 0.0, self.a1), ("a2", self.a1, self.a2), ("a3", self.a2, self.a3), ("a3", self.a3, 100.0)):
            if not low < a:
                raise SchemaError(
                    name,
                    "knot times must be strictly increasing 0 < a1 < a2 < a3 < 100 (%),"
                    f" got a1={self.a1:g}, a2={self.a2:g}, a3={self.a3:g}",
                )

    @classmethod
    def of(cls, values: Any) -> Profile:
        """A profile from six numbers ``[a1, b1, a2, b2, a3, b3]`` (a list, a tuple, a numpy
        array); ``SchemaError`` saying which field is wrong."""
        if isinstance(values, Profile):
            return values
        if isinstance(values, np.ndarray):
            data: Any = values.tolist()
        elif isinstance(values, (list, tuple)):
            data = [v.item() if isinstance(v, np.generic) else v for v in values]
        else:
            data = values
        return schema.build(cls, data)

    def __iter__(self) -> Iterator[float]:
        return iter((self.a1, self.b1, self.a2, self.b2, self.a3, self.b3))

    def __len__(self) -> int:
        return 6

    @overload
    def __getitem__(self, i: int) -> float: ...
    @overload
    def __getitem__(self, i: slice) -> tuple[float, ...]: ...
    def __getitem__(self, i: int | slice) -> float | tuple[float, ...]:
        return (self.a1, self.b1, self.a2, self.b2, self.a3, self.b3)[i]

    def torques(self) -> tuple[float, float, float]:
        """``(b1, b2, b3)``, Nm."""
        return self.b1, self.b2, self.b3


@dataclass(frozen=True)
class TableRow(schema.Value):
    """One row of a profile table: the profile assisted with at one walking speed."""

    speed_mps: float = field(ge=MIN_TABLE_SPEED_MPS, le=MAX_TABLE_SPEED_MPS, doc="m/s, the walking speed this row assists")
    params: Profile = field(doc="the profile at that speed")

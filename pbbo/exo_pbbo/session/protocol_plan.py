"""A protocol day's plan: which condition at which speed, in what order, with which rest before it.

Pure functions of the protocol file, the wearer and a seed; ``exo protocol run`` walks the
plan, and stores it (with the seed) so the order a wearer walked can be read back and redrawn.

* Speeds: ``speeds_mps`` (m/s) walked one block after another; empty: the one ``speed_mps``.
* Order within a block: ``condition_order: fixed`` (as listed) or ``randomized`` (shuffled
  per block); the blocks themselves: ``speed_order: fixed`` or ``randomized``.
* Seed: a randomized order is drawn from :func:`wearer_seed` (``seed`` in the file, mixed with
  the wearer's name, so each wearer has an order of their own and the same one every run);
  with ``seed: null`` a fresh seed is drawn for the run. Either way the seed is stored.
* Rest: ``rest_s`` (s) before every condition but the first, ``block_rest_s`` (s) instead
  before the first condition of a new speed block (the paper: 5 min breaks every 15 min of walking).
"""

from __future__ import annotations

import random
import secrets
import zlib
from dataclasses import dataclass

from exo_protocol.config_loader import ConfigError, setting

ORDERS = ("fixed", "randomized")


@dataclass(frozen=True)
class ConditionSpec:
    """One condition of the protocol file."""

    name: str = setting(max_len=64, doc='e.g. "No Exo", "Assist Off", "Assist On"')
    mode: str = setting(choices=("none", "transparent", "table", "off"), doc="what the daemon does meanwhile")
    duration_s: float = setting(gt=0, le=7200, doc="s")
    speed_mps: float | None = setting(None, gt=0, le=3.0, doc="m/s on the treadmill (default: each of the protocol's speeds)")

    def validate(self) -> None:
        if not self.name.strip():
            raise ConfigError("name", "a condition needs a name (it marks the recordings and the store)")
        if any(not c.isprintable() for c in self.name):
            raise ConfigError("name", f"a condition's name must be printable text, got {self.name!r}")


@dataclass(frozen=True)
class ProtocolFile:
    """``config/protocol.yaml``: the conditions, the speeds, their order and the rests."""

    conditions: list[ConditionSpec] = setting(max_len=50)
    speed_mps: float | None = setting(1.0, gt=0, le=3.0, doc="m/s, the treadmill's speed (null: overground) when speeds_mps is empty")
    speeds_mps: list[float] = setting([], gt=0, le=3.0, max_len=10, doc="m/s, one block of every condition at each speed")
    condition_order: str = setting("fixed", choices=ORDERS, doc="within each speed block: as listed, or shuffled per wearer")
    speed_order: str = setting("fixed", choices=ORDERS, doc="the speed blocks: as listed, or shuffled per wearer")
    seed: int | None = setting(None, ge=0, le=2**31 - 1, doc="randomized orders: mixed with the wearer's name (null: a new seed each run)")
    rest_s: float = setting(0.0, ge=0, le=3600, doc="s of rest, counted down, between two conditions of a speed block")
    block_rest_s: float = setting(0.0, ge=0, le=3600, doc="s of rest, counted down, before a new speed block")

    def validate(self) -> None:
        if not self.conditions:
            raise ConfigError("conditions", "a protocol needs at least one condition")
        names = [c.name.strip().casefold() for c in self.conditions]
        for i, n in enumerate(names):
            if n in names[:i]:
                raise ConfigError(f"conditions[{i}].name", f"{self.conditions[i].name!r} is named twice: each condition needs its own name")
        for i, v in enumerate(self.speeds_mps):
            if v in self.speeds_mps[:i]:
                raise ConfigError(f"speeds_mps[{i}]", f"{v:g} m/s is listed twice: each speed is one block")
        if len(self.speeds_mps) > 1:
            for i, c in enumerate(self.conditions):
                if c.speed_mps is not None:
                    raise ConfigError(f"conditions[{i}].speed_mps", "a condition's own speed cannot be combined with several speeds_mps"
                                      " (each condition is walked at each of them): remove one")  # fmt: skip


@dataclass(frozen=True)
class Step:
    """One condition of the day."""

    index: int  # 0-based position in the day
    name: str
    mode: str
    duration_s: float  # s
    speed_mps: float | None  # m/s on the treadmill (None: overground)
    block: int  # 0-based speed block
    rest_s: float  # s of rest before it (0 for the first)

    def as_dict(self) -> dict[str, object]:
        """The step as stored (JSON)."""
        return {"index": self.index, "name": self.name, "mode": self.mode, "duration_s": self.duration_s,
                "speed_mps": self.speed_mps, "block": self.block, "rest_s": self.rest_s}  # fmt: skip


def wearer_seed(seed: int, wearer: str) -> int:
    """The seed of ``wearer``'s randomized order: the file's ``seed`` mixed with the wearer's name (31 bits)."""
    return (zlib.crc32(wearer.strip().casefold().encode()) ^ (seed * 2654435761)) & 0x7FFFFFFF


def fresh_seed() -> int:
    """A new seed (31 bits) for a run whose file gives none."""
    return secrets.randbits(31)


def speeds(protocol: ProtocolFile) -> list[float | None]:
    """The speed blocks in the file's order (m/s; [None]: overground)."""
    return list(protocol.speeds_mps) if protocol.speeds_mps else [protocol.speed_mps]


def needs_seed(protocol: ProtocolFile) -> bool:
    """Whether the plan draws anything at random."""
    return protocol.condition_order == "randomized" or (protocol.speed_order == "randomized" and len(speeds(protocol)) > 1)


def plan(protocol: ProtocolFile, seed: int) -> list[Step]:
    """The day's steps; ``seed`` (the wearer's, :func:`wearer_seed` or :func:`fresh_seed`) draws the randomized orders."""
    rng = random.Random(seed)
    blocks = speeds(protocol)
    if protocol.speed_order == "randomized":
        rng.shuffle(blocks)
    out: list[Step] = []
    for b, v in enumerate(blocks):
        conds = list(protocol.conditions)
        if protocol.condition_order == "randomized":
            rng.shuffle(conds)
        for j, c in enumerate(conds):
            rest = 0.0 if not out else (protocol.block_rest_s if j == 0 else protocol.rest_s)
            speed = c.speed_mps if c.speed_mps is not None else v
            out.append(Step(len(out), c.name, c.mode, c.duration_s, speed, b, rest))
    return out


def walking_s(steps: list[Step]) -> float:
    """s walked in the plan (rests excluded)."""
    return sum(s.duration_s for s in steps)


def total_s(steps: list[Step]) -> float:
    """s the plan takes, rests included (prompts excluded)."""
    return sum(s.duration_s + s.rest_s for s in steps)

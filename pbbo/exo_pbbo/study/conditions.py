"""A recording's conditions: its condition marks paired into windows on the wall clock."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from exo_pbbo.study.tables import InputError


@dataclass(frozen=True)
class Condition:
    """One walked condition (e.g. "Assist On" at 1.0 m/s) on the wall clock."""

    name: str
    speed_mps: float | None  # None: overground
    start: float  # s since the Unix epoch
    end: float
    wearer: str = ""
    label: str = ""
    closed: bool = True  # False: no end mark (the recording's end, or the next start, ended it)

    @property
    def duration_s(self) -> float:
        return self.end - self.start

    def steady(self, steady_s: float) -> tuple[float, float]:
        """The steady-state window: the last ``steady_s`` seconds (the whole condition if shorter)."""
        return (max(self.start, self.end - steady_s), self.end)

    @property
    def key(self) -> str:
        speed = "overground" if self.speed_mps is None else f"{self.speed_mps:g} m/s"
        return f"{self.name} @ {speed}" + (f" ({self.label})" if self.label else "")


def conditions_from_marks(marks: list[dict[str, Any]], recording_end: float | None = None, source: str = "") -> list[Condition]:
    """Pair start and end marks (same condition and speed); a start left open ends at the next start or the recording's end."""
    out: list[Condition] = []
    open_: dict[tuple[str, float | None], dict[str, Any]] = {}
    for m in sorted(marks, key=lambda r: r["t_wall"]):
        key = (m["condition"], m.get("speed_mps"))
        if m["edge"] == "start":
            for k, st in list(open_.items()):  # a new start ends what was left open
                out.append(_cond(st, m["t_wall"], closed=False))
                del open_[k]
            open_[key] = m
        else:
            if key in open_:
                out.append(_cond(open_.pop(key), m["t_wall"], closed=True))
    for st in open_.values():
        if recording_end is not None and recording_end > st["t_wall"]:
            out.append(_cond(st, recording_end, closed=False))
    out.sort(key=lambda c: c.start)
    if not out:
        raise InputError(f"recording {source}: no condition marks (start and end of No Exo / Assist Off / Assist On)")
    return out


def _cond(start: dict[str, Any], end: float, closed: bool) -> Condition:
    return Condition(
        start["condition"], start.get("speed_mps"), start["t_wall"], end, start.get("wearer", ""), start.get("label", ""), closed
    )

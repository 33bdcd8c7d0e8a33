"""Calibrating the speed model ``v = A exp(K T) + B`` (paper eq. 24) for one wearer.

Pairs ``(cycle time s, treadmill speed m/s)`` come from a file or from recording a running
daemon at known treadmill speeds (``exo daemon calibrate --record --speed V``). A fit is
refused, with the reason, when it could not mean anything: a row that is not two finite
positive numbers (never silently skipped), fewer than three distinct speeds (three
parameters), only three pairs (nothing left over to judge the fit by), or a fit that did not
converge or is undetermined (:func:`~exo_daemon.gait.cycle_detector.fit_speed_model`). A fit
that passes is reported with its quality: RMSE and R^2 over all pairs, and the mean residual
per speed.

:func:`write_speed_model` puts A, B, K into ``exo.yaml``'s ``gait:`` section in place,
keeping every comment and every other line, and only after the new file loads.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from exo_daemon.gait.cycle_detector import SpeedFitRefused, fit_speed_model
from exo_protocol.config_loader import ConfigError


class CalibrationRefused(ValueError):
    """The pairs cannot give a speed model; ``str()`` says why."""


@dataclass(frozen=True)
class SpeedFit:
    a: float  # m/s
    b: float  # m/s
    k: float  # 1/s
    n: int  # pairs
    rmse_mps: float
    r2: float
    residual_by_speed: dict[float, float]  # m/s: mean (fitted - true) at each treadmill speed

    def predict(self, cycle_time_s: float) -> float:
        return self.a * math.exp(self.k * cycle_time_s) + self.b


PAIR_CYCLE_S = (0.4, 4.0)  # s: what a walking gait cycle can last, and the belt's walking speeds
PAIR_SPEED_MPS = (0.1, 3.0)  # m/s


def walk_problem(cycle_time_s: float | None, speed_mps: float) -> str | None:
    """Why a (cycle time s, treadmill speed m/s) cannot be a walk on a treadmill, or None;
    ``cycle_time_s`` None checks the speed alone (``--record --speed``)."""
    t_ok = cycle_time_s is None or PAIR_CYCLE_S[0] <= cycle_time_s <= PAIR_CYCLE_S[1]
    if t_ok and PAIR_SPEED_MPS[0] <= speed_mps <= PAIR_SPEED_MPS[1]:
        return None
    return (f"not a walk: a gait cycle is {PAIR_CYCLE_S[0]:g}-{PAIR_CYCLE_S[1]:g} s and a walking speed "
            f"{PAIR_SPEED_MPS[0]:g}-{PAIR_SPEED_MPS[1]:g} m/s")  # fmt: skip


def read_pairs(text: str, where: str = "pairs") -> list[tuple[float, float]]:
    """``cycle_time_s,speed_mps`` rows (a header line and ``#`` comments allowed)."""
    rows = []
    for i, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")]
        if i == 1 and not _number(cells[0]):  # a header: it must name the two columns in this order
            if [c.lower() for c in cells[:2]] != ["cycle_time_s", "speed_mps"]:
                raise CalibrationRefused(f"{where}:1: the header must begin 'cycle_time_s,speed_mps', got {line[:60]!r}")
            continue
        if len(cells) < 2 or not (_number(cells[0]) and _number(cells[1])):
            raise CalibrationRefused(f"{where}:{i}: expected 'cycle_time_s,speed_mps', got {line[:60]!r}")
        t, v = float(cells[0]), float(cells[1])
        if not (math.isfinite(t) and math.isfinite(v)) or t <= 0 or v <= 0:
            raise CalibrationRefused(f"{where}:{i}: a cycle time and a speed must be finite and > 0, got {line[:60]!r}")
        if why := walk_problem(t, v):
            raise CalibrationRefused(f"{where}:{i}: {why}, got {line[:60]!r}")
        rows.append((t, v))
    return rows


def _number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def fit(pairs: Sequence[tuple[float, float]]) -> SpeedFit:
    """Least-squares A, B, K (:func:`~exo_daemon.gait.cycle_detector.fit_speed_model`) with the fit's quality."""
    if not pairs:
        raise CalibrationRefused("no pairs to fit")
    t = np.array([p[0] for p in pairs], dtype=float)
    v = np.array([p[1] for p in pairs], dtype=float)
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))) or np.any(t <= 0) or np.any(v <= 0):
        raise CalibrationRefused("every cycle time and speed must be finite and > 0")
    speeds = sorted({round(float(x), 3) for x in v})
    if len(speeds) < 3:
        raise CalibrationRefused(
            f"need pairs at three or more speeds to fit A, B and K, got {len(speeds)} ({', '.join(f'{s:g}' for s in speeds)} m/s)"
        )
    if t.size <= 3:
        raise CalibrationRefused(
            f"{t.size} pairs for 3 parameters: the curve passes through every pair, so the fit's quality cannot be estimated"
            " (record more strides)"
        )
    try:
        a, b, k = fit_speed_model(t, v)
    except SpeedFitRefused as err:
        raise CalibrationRefused(str(err)) from None
    if k >= 0:
        raise CalibrationRefused(f"the fit is undetermined (A {a:.3g}, B {b:.3g}, K {k:.3g}): the pairs do not pin the curve")
    pred = a * np.exp(k * t) + b
    res = pred - v
    ss_tot = float(np.sum((v - v.mean()) ** 2))
    r2 = 1.0 - float(np.sum(res**2)) / ss_tot if ss_tot > 0 else float("nan")
    by_speed = {s: float(np.mean(res[np.isclose(np.round(v, 3), s)])) for s in speeds}
    return SpeedFit(float(a), float(b), float(k), len(pairs), float(np.sqrt(np.mean(res**2))), r2, by_speed)


def report(f: SpeedFit) -> str:
    """The fit and its quality, in words."""
    lines = [
        f"speed model v = A exp(K T) + B from {f.n} pairs at {len(f.residual_by_speed)} speeds:",
        f"  A = {f.a:.4f} m/s, B = {f.b:.4f} m/s, K = {f.k:.4f} 1/s",
        f"  RMSE {f.rmse_mps:.4f} m/s, R^2 {f.r2:.4f}",
        "  mean residual (fitted - treadmill) per speed: " + ", ".join(f"{s:g} m/s: {r:+.4f}" for s, r in f.residual_by_speed.items()),
    ]
    if len(f.residual_by_speed) == 3:
        lines.append("  (three speeds fix three parameters: a fourth speed would show the model's own error)")
    return "\n".join(lines)


_KEYS = ("speed_a", "speed_b", "speed_k")


def _yaml_value(value: float | bool) -> str:
    return ("true" if value else "false") if isinstance(value, bool) else f"{value:.4f}"


def set_gait_keys(yaml_text: str, values: dict[str, float | bool]) -> str:
    """``exo.yaml``'s text with the ``gait:`` keys in ``values`` set, every other line and comment kept
    (a key not in the file is added at the section's top)."""
    values = dict(values)
    lines = yaml_text.splitlines(keepends=True)
    start = next((i for i, ln in enumerate(lines) if re.match(r"^gait:\s*(#.*)?$", ln)), None)
    if start is None:
        body = "".join(f"  {key}: {_yaml_value(val)}\n" for key, val in values.items())
        return yaml_text + ("" if yaml_text.endswith("\n") or not yaml_text else "\n") + "gait:\n" + body
    end = next((i for i in range(start + 1, len(lines)) if re.match(r"^\S", lines[i])), len(lines))
    for i in range(start + 1, end):
        m = re.match(r"^([ \t]+)([a-z_]+)([ \t]*:[ \t]*)([^#\n]*?)([ \t]*)(#.*)?(\n?)$", lines[i])
        if m and m.group(2) in values:
            value = _yaml_value(values.pop(m.group(2)))
            pad = " " * max(2, len(m.group(4)) + len(m.group(5)) - len(value))  # the comment stays in its column
            comment = f"{pad}{m.group(6)}" if m.group(6) else ""
            lines[i] = f"{m.group(1)}{m.group(2)}{m.group(3)}{value}{comment}{m.group(7)}"
    indent = "  "
    for i in range(start + 1, end):
        m = re.match(r"^(\s+)\S", lines[i])
        if m:
            indent = m.group(1)
            break
    extra = "".join(f"{indent}{key}: {_yaml_value(val)}\n" for key, val in values.items())
    lines.insert(start + 1, extra)
    return "".join(lines)


def set_speed_model(yaml_text: str, a: float, b: float, k: float) -> str:
    """``exo.yaml``'s text with ``gait.speed_a/b/k`` set, every other line and comment kept."""
    return set_gait_keys(yaml_text, dict(zip(_KEYS, (a, b, k))))


def write_speed_model(path: Path, a: float, b: float, k: float) -> None:
    """Set A, B, K in ``path`` (an exo.yaml) in place; ``ConfigError`` (nothing written) if the result would not load."""
    write_gait_keys(path, dict(zip(_KEYS, (a, b, k))))


def write_gait_keys(path: Path, values: dict[str, float | bool], source: Path | None = None) -> None:
    """Set the ``gait:`` keys ``values`` in ``path`` (an exo.yaml), the rest of it (every line
    and comment) as in ``source`` (default: ``path`` itself: a first own copy of the shipped
    file names that). ``ConfigError`` (nothing written) if the result would not load as every
    reader loads it, or if it cannot be written."""
    from exo_daemon.settings import load_exo_config
    from exo_protocol.config_loader import ConfigError, read_config_text, replace_config_file

    text = set_gait_keys(read_config_text(source or path), values)

    def loads(tmp: Path) -> None:  # as every reader will, its errors naming the file written
        try:
            load_exo_config(tmp)
        except ConfigError as err:
            raise ConfigError(str(path), str(err).split(": ", 1)[-1].replace(tmp.name, path.name)) from None

    try:
        replace_config_file(path, text, check=loads)
    except OSError as err:
        raise ConfigError(str(path), f"cannot be written: {err.strerror or err}") from None


__all__ = ["CalibrationRefused", "ConfigError", "SpeedFit", "fit", "read_pairs", "report", "set_speed_model", "write_speed_model"]

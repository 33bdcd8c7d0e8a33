"""The profile table's file: one set of rules for every change, atomic saves, a last good copy.

Whatever a table comes from (``profiles.yaml``, a ``table_set`` over Zenoh, a session's
result), :func:`table_from_rows` checks it by the same rules: the loader's field rules of
:class:`daemon.settings.ProfileEntry` (a speed in [0.1, 2.5] m/s, six finite numbers), the
table's own (distinct speeds, knots that never cross, every row inside the safe bounds)
and the daemon's torque limit. A change that fails any of them is refused before anything
is applied or written.

:func:`save_table` writes ``profiles.yaml`` atomically (a crash leaves the old file or the
new one) and then the same text to ``profiles.last-good.yaml`` beside it. At start
:func:`load_table` falls back on that copy when ``profiles.yaml`` does not load, and on an
empty table (no assistance at any speed) when neither does, so a bad file can never stop
the daemon from starting: it starts with the reason in :attr:`LoadedTable.problem`.
"""

from __future__ import annotations

import logging
import os
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from daemon.control.profile_table import ProfileTable
from daemon.settings import ProfileTableFile
from shared.config_loader import DEFAULT_CONFIG_DIR, ConfigError, build, load_yaml
from shared.safe_bounds import SafeBounds

log = logging.getLogger("exo.table")
HEADER = "# Written by the exo daemon; per-speed profiles [a1 %, b1 Nm, a2 %, b2 Nm, a3 %, b3 Nm].\n"


class TableRefused(ValueError):
    """A table change that breaks a rule; ``str()`` says which row and why."""


def _over_torque(params: list[float], peak_torque_nm: float) -> str:
    over = [f"{n}={v:g} Nm" for n, v in zip(("b1", "b2", "b3"), (params[1], params[3], params[5])) if abs(v) > peak_torque_nm]
    return f"{', '.join(over)} beyond the daemon's torque limit {peak_torque_nm:g} Nm" if over else ""


def check_torque(table: ProfileTable, peak_torque_nm: float | None) -> None:
    """``TableRefused`` if a row asks more torque than the daemon's limiter allows (Nm)."""
    if peak_torque_nm is None:
        return
    for row in table.rows():
        why = _over_torque(row["params"], peak_torque_nm)
        if why:
            raise TableRefused(f"row {row['speed_mps']:g} m/s: {why}")


def check_profile(params: list[float], bounds: SafeBounds, peak_torque_nm: float) -> None:
    """``TableRefused`` unless ``params`` is a profile the daemon may apply as a trial: inside
    the safe bounds (so six finite numbers whose knots never cross) and within the torque limit."""
    why = bounds.violations(params)
    if why:
        raise TableRefused("trial profile refused: " + "; ".join(why))
    over = _over_torque([float(v) for v in params], peak_torque_nm)
    if over:
        raise TableRefused(f"trial profile refused: {over}")


def table_from_rows(rows: Iterable[Mapping[str, Any]], bounds: SafeBounds, peak_torque_nm: float | None = None) -> ProfileTable:
    """A table from plain rows ``{"speed_mps": v, "params": [...]}`` checked by every rule; ``TableRefused`` if not."""
    try:
        raw = build(ProfileTableFile, {"profiles": [dict(r) for r in rows]})
        table = ProfileTable([(e.speed_mps, e.params) for e in raw.profiles], bounds)
    except ValueError as err:  # ConfigError names the row's path, ProfileTable says which row
        raise TableRefused(str(err)) from None
    check_torque(table, peak_torque_nm)
    return table


def with_row(table: ProfileTable, speed_mps: float, params: list[float], peak_torque_nm: float | None = None) -> ProfileTable:
    """``table`` with the row at ``speed_mps`` added or replaced, by the same rules."""
    rows = {r["speed_mps"]: r for r in table.rows()}
    rows[float(speed_mps)] = {"speed_mps": float(speed_mps), "params": [float(v) for v in params]}
    return table_from_rows(rows.values(), table.bounds, peak_torque_nm)


def last_good_path(path: Path) -> Path:
    """Where the last table that loaded is kept: ``profiles.last-good.yaml`` beside ``path``."""
    return path.with_name(f"{path.stem}.last-good{path.suffix or '.yaml'}")


def _write_atomically(text: str, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=".yaml")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def table_text(table: ProfileTable) -> str:
    return HEADER + yaml.safe_dump({"profiles": table.rows()}, sort_keys=False, default_flow_style=None)


def save_table(table: ProfileTable, path: Path) -> None:
    """Write ``path`` atomically, then its last-good copy (the table was checked when made)."""
    text = table_text(table)
    _write_atomically(text, path)
    _write_atomically(text, last_good_path(path))


def read_table(path: str | Path, bounds: SafeBounds, peak_torque_nm: float | None = None) -> ProfileTable:
    """Load one table file; ``ConfigError`` naming the file and what is wrong."""
    path = Path(path)
    raw = load_yaml(ProfileTableFile, path)
    try:
        return table_from_rows(({"speed_mps": e.speed_mps, "params": e.params} for e in raw.profiles), bounds, peak_torque_nm)
    except TableRefused as err:
        raise ConfigError(f"{path.name}: profiles", str(err)) from None


@dataclass(frozen=True)
class LoadedTable:
    table: ProfileTable
    source: Path | None  # the file it came from (None: the empty table)
    problem: str | None  # why profiles.yaml itself was not used, or None


def load_table(path: Path, bounds: SafeBounds, peak_torque_nm: float | None = None) -> LoadedTable:
    """``path``'s table, else its last good copy, else an empty table; never raises for a bad file."""
    try:
        return LoadedTable(read_table(path, bounds, peak_torque_nm), path, None)
    except ConfigError as err:
        problem = f"{path.name} did not load ({err})"
    backup = last_good_path(path)
    try:
        table = read_table(backup, bounds, peak_torque_nm)
    except ConfigError as err:
        log.error("%s; neither did %s (%s): no assistance until a table is set", problem, backup.name, err.message)
        return LoadedTable(ProfileTable([], bounds), None, f"{problem}; no last good table either: no assistance until one is set")
    log.error("%s; using the last good table %s", problem, backup.name)
    return LoadedTable(table, backup, f"{problem}; using the last good table {backup.name}")


def load_profile_table(
    path: str | Path | None = None, bounds: SafeBounds | None = None, peak_torque_nm: float | None = None
) -> ProfileTable:
    """Strictly load ``profiles.yaml`` (default: the config folder's); ``ConfigError`` if it does not load."""
    return read_table(Path(path or DEFAULT_CONFIG_DIR / "profiles.yaml"), bounds or SafeBounds(), peak_torque_nm)

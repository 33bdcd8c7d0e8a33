"""The profile table's file: one set of rules for every change, atomic saves, a last good copy.

Whatever a table comes from (``profiles.yaml``, a ``table_set`` over Zenoh, a session's
result), its rows are :class:`exo_protocol.profile.TableRow` values (a speed in [0.1, 2.5] m/s,
a profile whose knots never cross, checked as each row is made) and the table is a
:class:`ProfileTable`, which holds distinct speeds only and admits each row by the daemon's
:class:`ProfileLimits` (its safe bounds and torque limit). A change that fails any of them
is refused before anything is applied or written.

``profiles.yaml`` holds the default table, each wearer's table and the wearer selected
(:class:`ProfileTables`). :func:`save_tables` writes it atomically (a crash leaves the old
file or the new one) and then the same text to ``profiles.last-good.yaml`` beside it. At
start :func:`load_tables` falls back on that copy when ``profiles.yaml`` does not load, and
on no table at all (no assistance at any speed) when neither does, so a bad file can never
stop the daemon from starting: it starts with the reason in :attr:`LoadedTables.problem`.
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

from exo_daemon.control.profile_limits import ProfileLimits
from exo_daemon.control.profile_table import ProfileTable
from exo_daemon.settings import ProfileTableFile
from exo_protocol import wire
from exo_protocol.config_loader import ConfigError, build, config_file, load_yaml, to_dict
from exo_protocol.safe_bounds import SafeBounds

log = logging.getLogger("exo.table")
HEADER = "# Written by the exo daemon; per-speed profiles [a1 %, b1 Nm, a2 %, b2 Nm, a3 %, b3 Nm].\n"


class TableRefused(wire.Refused):
    """A table, as plain rows, that breaks a rule; ``str()`` says which row and why."""


def table_from_rows(rows: Iterable[Mapping[str, Any]], bounds: SafeBounds, peak_torque_nm: float | None = None) -> ProfileTable:
    """A table from plain rows ``{"speed_mps": v, "params": [...]}`` (as in ``profiles.yaml``)
    checked by every rule, admitted by ``bounds`` and the torque limit ``peak_torque_nm`` (Nm);
    ``TableRefused`` if not (its code ``bad_request`` or ``out_of_bounds``)."""
    try:
        raw = build(ProfileTableFile, {"profiles": [dict(r) for r in rows]})
        return ProfileTable(raw.profiles, ProfileLimits(bounds, peak_torque_nm))
    except wire.Refused as err:
        raise TableRefused(err.code, str(err)) from None
    except ValueError as err:  # ConfigError naming the row's path
        raise TableRefused(wire.Code.BAD_REQUEST, str(err)) from None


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


def save_table(table: ProfileTable, path: Path) -> None:
    """Write ``path`` with ``table`` as its default table and no wearer's (tests, the demo's seed file)."""
    save_tables(ProfileTables(table, {}), path)


def read_table(path: str | Path, bounds: SafeBounds, peak_torque_nm: float | None = None) -> ProfileTable:
    """The table ``path`` assists with (the selected wearer's, else the default); ``ConfigError`` naming the file."""
    return read_tables(path, bounds, peak_torque_nm).active()


def load_profile_table(
    path: str | Path | None = None, bounds: SafeBounds | None = None, peak_torque_nm: float | None = None
) -> ProfileTable:
    """Strictly load the table ``profiles.yaml`` assists with (default: the config folder's); ``ConfigError`` if it does not load."""
    return read_table(Path(path or config_file("profiles.yaml")), bounds or SafeBounds(), peak_torque_nm)


# --- one table per wearer ----------------------------------------------------------------------
@dataclass(frozen=True)
class ProfileTables:
    """The default table, each wearer's table, and the wearer selected to be assisted.

    Assistance uses :meth:`active`: the selected wearer's table, or the default one when no
    wearer is selected or the selected wearer has no rows yet (the default rows are the
    shipped, gentle profiles). Every table in it was checked by :func:`table_from_rows`.
    """

    default: ProfileTable
    wearers: dict[str, ProfileTable]
    selected: str = ""

    def table_for(self, wearer: str) -> ProfileTable:
        """``wearer``'s own table ('' the default table); an empty table for a wearer without one."""
        if not wearer:
            return self.default
        return self.wearers.get(wearer, ProfileTable([], self.default.limits))

    def active(self) -> ProfileTable:
        """The table assistance uses now."""
        own = self.wearers.get(self.selected)
        return own if own is not None and len(own) else self.default

    def with_table(self, wearer: str, table: ProfileTable) -> ProfileTables:
        if not wearer:
            return ProfileTables(table, self.wearers, self.selected)
        return ProfileTables(self.default, self.wearers | {wearer: table}, self.selected)

    def with_selected(self, wearer: str) -> ProfileTables:
        """The same tables with ``wearer`` selected (a wearer without a table gets an empty one)."""
        wearers = self.wearers if not wearer or wearer in self.wearers else self.wearers | {wearer: ProfileTable([], self.default.limits)}
        return ProfileTables(self.default, wearers, wearer)

    def text(self) -> str:
        data: dict[str, Any] = {"selected": self.selected, "profiles": to_dict(self.default.rows)}
        data["wearers"] = {name: to_dict(t.rows) for name, t in sorted(self.wearers.items())}
        return HEADER + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, allow_unicode=True)


def save_tables(tables: ProfileTables, path: Path) -> None:
    """Write ``path`` atomically, then its last-good copy (every table was checked when made)."""
    text = tables.text()
    _write_atomically(text, path)
    _write_atomically(text, last_good_path(path))


def read_tables(path: str | Path, bounds: SafeBounds, peak_torque_nm: float | None = None) -> ProfileTables:
    """Load ``profiles.yaml`` with every wearer's table, admitted by ``bounds`` and the torque
    limit ``peak_torque_nm`` (Nm); ``ConfigError`` naming the file and what is wrong."""
    path = Path(path)
    raw = load_yaml(ProfileTableFile, path)
    limits = ProfileLimits(bounds, peak_torque_nm)
    try:
        default = ProfileTable(raw.profiles, limits)
    except wire.Refused as err:
        raise ConfigError(f"{path.name}: profiles", str(err)) from None
    wearers = {}
    for name, rows in raw.wearers.items():
        try:
            wearers[name] = ProfileTable(rows, limits)
        except wire.Refused as err:
            raise ConfigError(f"{path.name}: wearers.{name}", str(err)) from None
    return ProfileTables(default, wearers, raw.selected)


@dataclass(frozen=True)
class LoadedTables:
    tables: ProfileTables
    source: Path | None  # the file they came from (None: no table at all)
    problem: str | None  # why profiles.yaml itself was not used, or None


def load_tables(path: Path, bounds: SafeBounds, peak_torque_nm: float | None = None) -> LoadedTables:
    """``path``'s tables, else their last good copy, else none; never raises for a bad file."""
    try:
        return LoadedTables(read_tables(path, bounds, peak_torque_nm), path, None)
    except ConfigError as err:
        problem = f"{path.name} did not load ({err})"
    backup = last_good_path(path)
    try:
        tables = read_tables(backup, bounds, peak_torque_nm)
    except ConfigError as err:
        log.error("%s; neither did %s (%s): no assistance until a table is set", problem, backup.name, err.message)
        empty = ProfileTable([], ProfileLimits(bounds, peak_torque_nm))
        return LoadedTables(ProfileTables(empty, {}), None, f"{problem}; no last good table either: no assistance until one is set")
    log.error("%s; using the last good tables %s", problem, backup.name)
    return LoadedTables(tables, backup, f"{problem}; using the last good table {backup.name}")

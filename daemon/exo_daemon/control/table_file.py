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
start :func:`load_tables` falls back on that copy when ``profiles.yaml`` does not load (an
empty or comment-only file among them: it holds no table), and on no table at all (no
assistance at any speed) when neither does, so a bad file can never stop the daemon from
starting: it starts with the reason in :attr:`LoadedTables.problem`.

A save never writes what could not be read back: :func:`save_tables` renders the file, reads
that text back by the same rules as at start (at most :data:`exo_protocol.wire.MAX_WEARERS`
wearers, 32 rows a table) and refuses the change with code ``full`` before anything is
written. It keeps the file's mode, its leading comment block, and every other comment where
it stood (:mod:`exo_daemon.control.table_comments`). A wearer is one wearer whatever the Unicode form or case of their name
(:func:`exo_protocol.wire.wearer_key`); a wearer without rows who is not selected holds
nothing, and is not kept in the file.
"""

from __future__ import annotations

import logging
import os
import stat
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from exo_daemon.control.profile_limits import ProfileLimits
from exo_daemon.control.profile_table import ProfileTable
from exo_daemon.control.table_comments import Comments, comments_of, with_comments
from exo_daemon.settings import ProfileTableFile
from exo_protocol import wire
from exo_protocol.config_loader import ConfigError, build, config_file, parse_yaml, read_config_text, replace_config_file, to_dict
from exo_protocol.safe_bounds import SafeBounds

log = logging.getLogger("exo.table")
#: libyaml's safe dumper and loader where PyYAML has them (the same YAML, several times faster:
#: a save renders the file and reads it back)
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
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


def _mode_of(path: Path) -> int | None:
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return None


def _write_atomically(text: str, path: Path, mode: int | None = None) -> None:
    """Replace ``path`` with ``text`` (a crash leaves the old file or the new one), keeping the
    file's mode; a new file gets ``mode`` (default 0600: it names wearers)."""
    replace_config_file(path, text, new_mode=0o600 if mode is None else mode)


def leading_comments(path: Path) -> str:
    """The comment block ``path`` starts with (a clinician's notes), kept when the daemon saves
    it; :data:`HEADER` when the file has none or cannot be read."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return HEADER
    lines = []
    for line in text.splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            break
        lines.append(line)
    while lines and not lines[-1].strip():
        lines.pop()
    return "\n".join(lines) + "\n" if any(line.strip() for line in lines) else HEADER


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

    def stored_name(self, wearer: str) -> str | None:
        """The name ``wearer``'s table is kept under (compared in NFC and case-folded:
        :func:`exo_protocol.wire.wearer_key`), '' for the default table, None if they have none."""
        if not wearer:
            return ""
        key = wire.wearer_key(wearer)
        return next((name for name in self.wearers if wire.wearer_key(name) == key), None)

    def name_of(self, wearer: str) -> str:
        """The name ``wearer`` is known by here: the stored one, else ``wearer`` in NFC."""
        found = self.stored_name(wearer)
        return wire.wearer_name(wearer) if found is None else found

    def is_selected(self, wearer: str) -> bool:
        return wire.wearer_key(wearer) == wire.wearer_key(self.selected)

    def table_for(self, wearer: str) -> ProfileTable:
        """``wearer``'s own table ('' the default table); an empty table for a wearer without one."""
        name = self.stored_name(wearer)
        if name == "":
            return self.default
        return self.wearers[name] if name is not None else ProfileTable([], self.default.limits)

    def active(self) -> ProfileTable:
        """The table assistance uses now."""
        own = self.wearers.get(self.selected)
        return own if own is not None and len(own) else self.default

    def with_table(self, wearer: str, table: ProfileTable) -> ProfileTables:
        """The same tables with ``wearer``'s replaced ('' the default); a wearer left without
        rows who is not selected is dropped."""
        if not wearer:
            return ProfileTables(table, self.wearers, self.selected)
        name = self.name_of(wearer)
        wearers = dict(self.wearers)
        if len(table) or name == self.selected:
            wearers[name] = table
        else:
            wearers.pop(name, None)
        return ProfileTables(self.default, wearers, self.selected)

    def with_selected(self, wearer: str) -> ProfileTables:
        """The same tables with ``wearer`` selected (a wearer without a table gets an empty one;
        the one selected before is dropped if it has no rows)."""
        name = self.name_of(wearer) if wearer else ""
        wearers = {n: t for n, t in self.wearers.items() if len(t) or n == name}
        if name and name not in wearers:
            wearers[name] = ProfileTable([], self.default.limits)
        return ProfileTables(self.default, wearers, name)

    def text(self, header: str = HEADER) -> str:
        data: dict[str, Any] = {"selected": self.selected, "profiles": to_dict(self.default.rows)}
        data["wearers"] = {name: to_dict(t.rows) for name, t in sorted(self.wearers.items())}
        return header + yaml.dump(data, Dumper=_DUMPER, sort_keys=False, default_flow_style=None, allow_unicode=True)


def file_text(tables: ProfileTables, path: Path, header: str = HEADER, comments: Comments | None = None) -> str:
    """The text ``path`` would hold with ``tables`` (and a person's ``comments`` where they
    stood), once read back by the rules of a start; ``wire.Refused`` (code ``full``) saying why
    if it could not be, as nothing is written."""
    where = path.name
    if len(tables.wearers) > wire.MAX_WEARERS:
        raise wire.Refused(
            wire.Code.FULL,
            f"refused, nothing changed: {where} holds at most {wire.MAX_WEARERS} wearers' tables and this would make"
            f" {len(tables.wearers)}; delete the rows of a wearer no longer assisted first (table_set delete_speed_mps)",
        )
    for name, table in [("", tables.default), *tables.wearers.items()]:
        if len(table) > wire.MAX_TABLE_ROWS:
            raise wire.Refused(
                wire.Code.FULL,
                f"refused, nothing changed: a table in {where} holds at most {wire.MAX_TABLE_ROWS} speeds and this would give"
                f" {name or 'the default'} table {len(table)}; replace a row or delete one first",
            )
    text = tables.text(header)
    if comments is not None:
        text = with_comments(text, comments)
    try:
        back = tables_from_data(yaml.load(text, Loader=_LOADER), where, tables.default.limits)  # noqa: S506 - a safe loader
    except (ConfigError, yaml.YAMLError) as err:
        raise wire.Refused(wire.Code.FULL, f"refused, nothing changed: {where} could not be read back after this change ({err})") from None
    if not _same(back, tables):
        raise wire.Refused(wire.Code.INTERNAL, f"refused, nothing changed: {where} would not read back as written")
    return text


def _same(a: ProfileTables, b: ProfileTables) -> bool:
    return (a.selected, a.default.rows, {n: t.rows for n, t in a.wearers.items()}) == (
        b.selected,
        b.default.rows,
        {n: t.rows for n, t in b.wearers.items()},
    )


def save_tables(tables: ProfileTables, path: Path) -> None:
    """Write ``path`` atomically, then its last-good copy, keeping ``path``'s comments (the
    leading block, and each one where it stood: :mod:`exo_daemon.control.table_comments`) and
    mode; ``wire.Refused`` (code ``full``), with nothing written, if the file could not be read
    back (:func:`file_text`)."""
    try:
        comments = comments_of(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError):
        comments = None
    text = file_text(tables, path, leading_comments(path), comments)
    _write_atomically(text, path)
    _write_atomically(text, last_good_path(path), _mode_of(path))


def tables_from_text(text: str, where: str, limits: ProfileLimits) -> ProfileTables:
    """Tables from the text of a ``profiles.yaml`` (``where`` names it in errors); ``ConfigError``
    if it does not load, an empty or comment-only file among them (it holds no table)."""
    return tables_from_data(parse_yaml(text, where), where, limits)


def tables_from_data(data: Any, where: str, limits: ProfileLimits) -> ProfileTables:
    """Tables from a ``profiles.yaml``'s parsed data (None: an empty file); ``ConfigError`` as
    :func:`tables_from_text`."""
    if data is None:
        raise ConfigError(where, "is empty or holds only comments: no table in it (the shipped profiles.yaml has 'profiles:')")
    try:
        raw = build(ProfileTableFile, data)
    except ConfigError as err:
        raise ConfigError(f"{where}: {err.path}", err.message) from None
    try:
        default = ProfileTable(raw.profiles, limits)
    except wire.Refused as err:
        raise ConfigError(f"{where}: profiles", str(err)) from None
    wearers = {}
    for name, rows in raw.wearers.items():
        try:
            wearers[wire.wearer_name(name)] = ProfileTable(rows, limits)
        except wire.Refused as err:
            raise ConfigError(f"{where}: wearers.{name}", str(err)) from None
    tables = ProfileTables(default, wearers)
    selected = tables.stored_name(raw.selected)
    assert selected is not None  # ProfileTableFile.validate: the selected wearer has a table in the file
    return ProfileTables(default, wearers, selected)


def read_tables(path: str | Path, bounds: SafeBounds, peak_torque_nm: float | None = None) -> ProfileTables:
    """Load ``profiles.yaml`` with every wearer's table, admitted by ``bounds`` and the torque
    limit ``peak_torque_nm`` (Nm); ``ConfigError`` naming the file and what is wrong."""
    path = Path(path)
    return tables_from_text(read_config_text(path), path.name, ProfileLimits(bounds, peak_torque_nm))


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

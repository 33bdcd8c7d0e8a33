"""The one config loader: YAML files -> typed, validated, frozen dataclasses.

Config classes declare their fields with :func:`exo_protocol.schema.field` (exported here as
:func:`setting`); :func:`load_yaml` reads a file and :func:`build` checks it with the one
validation engine (:mod:`exo_protocol.schema`), so every problem is a :class:`ConfigError`
that names the file and the key path and says what was expected. On top of the engine's
rules, a file is refused when it is not readable text (binary bytes, a directory), not
valid YAML, or names a key twice (YAML would silently keep the last).
"""

from __future__ import annotations

import dataclasses
import os
import stat
import tempfile
import typing
from collections.abc import Callable, Hashable
from importlib import resources
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, TypeVar

import yaml

from exo_protocol import schema

T = TypeVar("T")

#: Entry-point group of the packages that ship config files: each file of a named package's
#: ``data/config/`` folder (its package data) is a shipped default.
SHIPPED_GROUP = "exo_pbbo.config_files"


def shipped_config_files() -> dict[str, Path]:
    """The config files the installed distributions ship (their defaults), by file name.

    On the exo's computer, with only ``exo-daemon`` installed, these are ``exo.yaml``,
    ``profiles.yaml`` and the router's; the laptop adds ``pbbo.yaml`` and ``protocol.yaml``."""
    found: dict[str, Path] = {}
    for ep in entry_points(group=SHIPPED_GROUP):
        folder = Path(str(resources.files(ep.value).joinpath("data", "config")))
        for path in sorted(folder.iterdir()) if folder.is_dir() else []:
            found.setdefault(path.name, path)
    return found


def user_config_dir() -> Path:
    """The user's own config folder: ``$XDG_CONFIG_HOME/exo-pbbo`` (``~/.config/exo-pbbo``)."""
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "exo-pbbo"


#: files a command writes (the daemon's profile table): they live in the user's folder from the start
WRITTEN = ("profiles.yaml",)


def config_dir() -> Path:
    """The folder the daemon saves its table in, and the one ``--config`` stands for.

    ``$EXO_CONFIG_DIR`` if set (the systemd unit sets ``/etc/exo-pbbo``, which ``exo install``
    fills); else the user's folder (:func:`user_config_dir`), into which the shipped table is
    copied on first use, so that the table the daemon saves lands in a folder the user owns,
    never among the installed files."""
    explicit = os.environ.get("EXO_CONFIG_DIR")
    if explicit:
        return Path(explicit)
    folder = user_config_dir()
    shipped = shipped_config_files()
    missing = [name for name in WRITTEN if name in shipped and not (folder / name).exists()]
    if missing:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            for name in missing:  # whole or not at all: an empty copy would hide the shipped file
                replace_config_file(folder / name, shipped[name].read_text(encoding="utf-8"))
        except OSError as err:
            raise ConfigError(str(folder), f"cannot create the user's config folder: {err.strerror or err}") from None
    return folder


def replace_config_file(path: Path, text: str, new_mode: int = 0o644, check: Callable[[Path], object] | None = None) -> None:
    """Replace ``path`` with ``text``: a crash leaves the old file or the new one. The new file
    is made beside it under a name of its own (never through a link planted there), keeps the
    old file's mode and group (a new file gets ``new_mode``), and is fsynced. ``check(tmp)``,
    if given, reads the new file first: what it raises leaves ``path`` as it was. ``OSError``
    if it cannot be written."""
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        old: os.stat_result | None = os.stat(path)
    except OSError:
        old = None
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=path.suffix or ".yaml")
    try:
        os.fchmod(fd, stat.S_IMODE(old.st_mode) if old is not None else new_mode)
        if old is not None and old.st_gid != os.getegid():
            try:
                os.fchown(fd, -1, old.st_gid)  # root writing /etc/exo-pbbo: the exo group keeps its access
            except OSError:
                pass
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        if check is not None:
            check(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def file_to_write(name: str) -> Path:
    """Where a command that changes the config file ``name`` writes it: where
    :func:`config_file` reads it from (``$EXO_CONFIG_DIR`` as it is, when set), unless that is
    a shipped file. Those are never written (an upgrade would replace the change, and in a
    source checkout they are the repository's): the change goes into the user's own copy
    (``~/.config/exo-pbbo/name``), written whole from the shipped text and the change together,
    and from then on every command reads that copy."""
    path = config_file(name)
    shipped = shipped_config_files().get(name)
    if os.environ.get("EXO_CONFIG_DIR") or shipped is None or not path.exists() or os.path.realpath(path) != os.path.realpath(shipped):
        return path
    return user_config_dir() / name


def config_file(name: str) -> Path:
    """Where the config file ``name`` (``exo.yaml``, ``pbbo.yaml``, ...) is read from.

    ``$EXO_CONFIG_DIR/name`` if that is set: an explicit folder is used as it is, and a file
    missing there is the reading command's error, never silently the shipped default. Else
    the user's own copy (``~/.config/exo-pbbo/name``) if there is one, else the shipped file:
    an upgrade brings new defaults to every file the user has not made their own."""
    explicit = os.environ.get("EXO_CONFIG_DIR")
    if explicit:
        return Path(explicit) / name
    if name in WRITTEN:
        return config_dir() / name
    own = user_config_dir() / name
    if own.exists():
        return own
    return shipped_config_files().get(name, own)


setting = schema.field
to_dict = schema.to_dict


class ConfigError(schema.SchemaError):
    """A config value is wrong. ``str(err)`` starts with the key path, e.g. ``optimizer.theta``."""


def build(cls: type[T], data: Any, path: str = "") -> T:
    """Build the config class ``cls`` from plain data; raise :class:`ConfigError` on any problem."""
    return schema.build(cls, data, path, ConfigError)


class _UniqueKeyLoader(yaml.SafeLoader):
    """A safe YAML loader that refuses a mapping naming the same key twice."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Hashable, Any]:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            line = key_node.start_mark.line + 1
            if key in seen:
                why = f"key {key!r} appears twice (lines {seen[key]} and {line}); YAML would keep only the last"
                raise yaml.constructor.ConstructorError(None, None, why, key_node.start_mark)
            seen[key] = line
        return super().construct_mapping(node, deep=deep)


def parse_yaml(text: str, where: str = "<text>") -> Any:
    """YAML text -> plain data, refusing duplicate keys; :class:`ConfigError` naming ``where``."""
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as err:
        raise ConfigError(where, f"not valid YAML: {err}") from None
    except RecursionError:
        raise ConfigError(where, "not valid YAML: nested too deeply") from None


def read_config_text(path: str | Path) -> str:
    """A config file's text; :class:`ConfigError` if it is missing, a directory, unreadable or not UTF-8 text."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(str(path), "file not found") from None
    except IsADirectoryError:
        raise ConfigError(str(path), "is a directory, not a file") from None
    except OSError as err:
        raise ConfigError(str(path), f"cannot be read: {err.strerror or err}") from None
    if b"\0" in raw:
        raise ConfigError(str(path), "is a binary file, not text")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(str(path), f"is not UTF-8 text (byte {err.start})") from None


def missing_keys(cls: type, data: Any, path: str = "") -> list[str]:
    """The key paths of ``cls`` that ``data`` does not name, into every section (a nested
    config class) it has; a key with a default counts too (for a file that must be complete)."""
    if not isinstance(data, dict):
        return []
    hints = typing.get_type_hints(cls)
    out: list[str] = []
    for f in dataclasses.fields(cls):
        key = f"{path}.{f.name}" if path else f.name
        tp = hints[f.name]
        if f.name not in data:
            out.append(key)
        elif dataclasses.is_dataclass(tp) and isinstance(tp, type) and not issubclass(tp, schema.Value):
            out += missing_keys(tp, data[f.name], key)
    return out


def load_yaml(cls: type[T], path: str | Path, complete: bool = False) -> T:
    """Read ``path`` and build ``cls`` from it; errors are prefixed with the file name.

    ``complete``: the file must name every key of every section (no default is taken silently:
    a file cut short, or empty, is an error naming the first key missing)."""
    path = Path(path)
    data = parse_yaml(read_config_text(path), str(path))
    if data is None and complete:
        first = ", ".join(f.name for f in dataclasses.fields(cls))  # type: ignore[arg-type]
        raise ConfigError(path.name, f"is empty or holds only comments: expected every section of the shipped file ({first})")
    try:
        out = build(cls, data or {})
    except ConfigError as err:
        raise ConfigError(f"{path.name}: {err.path}", err.message) from None
    missing = missing_keys(cls, data) if complete else []
    if missing:
        more = f" (and {len(missing) - 1} more: {', '.join(missing[1:6])}{', ...' if len(missing) > 6 else ''})" if len(missing) > 1 else ""
        raise ConfigError(
            f"{path.name}: {missing[0]}",
            f"required key is missing{more}; every key is in the shipped {path.name} (a file cut short?)",
        )
    return out

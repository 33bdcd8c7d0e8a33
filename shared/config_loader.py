"""The one config loader: YAML -> typed, validated, frozen dataclasses.

Every config class in the project is a ``@dataclass(frozen=True)`` whose fields carry
their constraints in ``metadata`` (see :func:`setting`). :func:`build` walks a mapping
into such a class and refuses, with a :class:`ConfigError` that names the key path and
what was expected:

* an unknown key (typos never pass silently),
* a value of the wrong type (``"abc"`` for a number, ``1.5`` for an integer),
* a value out of range or not among the allowed choices,
* whatever a class's own ``validate()`` finds (cross-field rules such as knots that
  could cross).

Missing keys take the field's default, so a YAML file only needs what it changes.
"""

from __future__ import annotations

import dataclasses
import os
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")

#: Where ``config/*.yaml`` lives: ``$EXO_CONFIG_DIR`` if set, else the repository's ``config/``.
DEFAULT_CONFIG_DIR = Path(os.environ.get("EXO_CONFIG_DIR", Path(__file__).resolve().parents[1] / "config"))


class ConfigError(ValueError):
    """A config value is wrong. ``str(err)`` starts with the key path, e.g. ``optimizer.theta``."""

    def __init__(self, path: str, message: str) -> None:
        self.path = path
        self.message = message
        super().__init__(f"{path or '<root>'}: {message}")


def setting(
    default: Any = dataclasses.MISSING,
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: tuple[Any, ...] | None = None,
    length: int | None = None,
    doc: str = "",
) -> Any:
    """A dataclass field with validation metadata. Lists/dicts defaults are copied per instance."""
    meta = {"ge": ge, "gt": gt, "le": le, "lt": lt, "choices": choices, "length": length, "doc": doc}
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda d=default: _deepcopy(d), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _deepcopy(value: Any) -> Any:
    if isinstance(value, list):
        return [_deepcopy(v) for v in value]
    if isinstance(value, dict):
        return {k: _deepcopy(v) for k, v in value.items()}
    return value


def _describe(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    if origin in (list, tuple):
        args = typing.get_args(tp)
        return f"a list of {_describe(args[0])}" if args else "a list"
    if origin is dict:
        return "a mapping"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return str(tp)


def _check_range(path: str, value: float, meta: dict[str, Any]) -> None:
    for key, ok, word in (
        ("ge", lambda v, b: v >= b, ">="),
        ("gt", lambda v, b: v > b, ">"),
        ("le", lambda v, b: v <= b, "<="),
        ("lt", lambda v, b: v < b, "<"),
    ):
        bound = meta.get(key)
        if bound is not None and not ok(value, bound):
            raise ConfigError(path, f"expected a value {word} {bound}, got {value!r}")


def _convert(path: str, tp: Any, value: Any, meta: dict[str, Any]) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            if type(None) in typing.get_args(tp):
                return None
            raise ConfigError(path, f"expected {_describe(args[0])}, got null")
        return _convert(path, args[0], value, meta)
    if dataclasses.is_dataclass(tp):
        return build(tp, value, path)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, f"expected true or false, got {value!r}")
        out: Any = value
    elif tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(path, f"expected an integer, got {value!r}")
        out = value
        _check_range(path, value, meta)
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(path, f"expected a number, got {value!r}")
        out = float(value)
        if out != out or out in (float("inf"), float("-inf")):
            raise ConfigError(path, f"expected a finite number, got {value!r}")
        _check_range(path, out, meta)
    elif tp is str:
        if not isinstance(value, str):
            raise ConfigError(path, f"expected a string, got {value!r}")
        out = value
    elif origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(path, f"expected {_describe(tp)}, got {value!r}")
        (inner, *_rest) = typing.get_args(tp) or (Any,)
        n = meta.get("length")
        if n is not None and len(value) != n:
            raise ConfigError(path, f"expected a list of {n} items, got {len(value)}")
        inner_meta = {k: v for k, v in meta.items() if k not in ("length", "choices")}
        items = [_convert(f"{path}[{i}]", inner, v, inner_meta) for i, v in enumerate(value)]
        out = tuple(items) if origin is tuple else items
    elif origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(path, f"expected a mapping, got {value!r}")
        ktype, vtype = typing.get_args(tp)
        out = {}
        for k, v in value.items():
            key = _convert(f"{path}.{k}", ktype, k, {})
            out[key] = _convert(f"{path}.{k}", vtype, v, meta)
    elif tp is Any:
        out = value
    else:  # pragma: no cover - a programming error in a config class
        raise TypeError(f"unsupported config type {tp!r} at {path}")
    choices = meta.get("choices")
    if choices is not None and out not in choices:
        raise ConfigError(path, f"expected one of {', '.join(map(repr, choices))}, got {value!r}")
    return out


def build(cls: type[T], data: Any, path: str = "") -> T:
    """Build the dataclass ``cls`` from a mapping; raise :class:`ConfigError` on any problem."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(path, f"expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(map(str, data)) - set(fields))
    if unknown:
        where = f"{path}.{unknown[0]}" if path else unknown[0]
        raise ConfigError(where, f"unknown key (known keys: {', '.join(sorted(fields))})")
    kwargs = {}
    for name, f in fields.items():
        sub = f"{path}.{name}" if path else name
        if name in data:
            kwargs[name] = _convert(sub, hints[name], data[name], dict(f.metadata))
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(sub, "required key is missing")
    obj = cls(**kwargs)
    validate = getattr(obj, "validate", None)
    if validate is not None:
        try:
            validate()
        except ConfigError as err:
            raise ConfigError(f"{path}.{err.path}" if path and err.path else (err.path or path), err.message) from None
    return obj


def to_dict(obj: Any) -> Any:
    """The plain-data form of a config object (inverse of :func:`build`)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def load_yaml(cls: type[T], path: str | Path) -> T:
    """Read ``path`` and build ``cls`` from it; errors are prefixed with the file name."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except FileNotFoundError:
        raise ConfigError(str(path), "file not found") from None
    except yaml.YAMLError as err:
        raise ConfigError(str(path), f"not valid YAML: {err}") from None
    try:
        return build(cls, data)
    except ConfigError as err:
        raise ConfigError(f"{path.name}: {err.path}", err.message) from None

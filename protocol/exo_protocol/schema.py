"""The one validation engine: plain data (YAML, JSON) -> typed, frozen dataclasses.

Every config class and every wire message is a ``@dataclass(frozen=True)`` whose fields
carry their rules in ``metadata`` (see :func:`field`). :func:`build` walks a mapping into
such a class and refuses, with a :class:`SchemaError` (or the subclass the caller names)
whose ``path`` says where (``optimizer.theta``, ``apply.params[2]``):

* an unknown key (typos never pass silently) or a missing required one,
* a value of the wrong type: types are exact (``true`` is not a number, ``1.0`` is not
  an integer, ``"1"`` is not a number),
* a non-finite number, or an integer too large to be a float where a float is wanted,
* a value out of range, not among the allowed choices, or a string or list longer than
  its ``max_len`` (so that no message can carry an unbounded field),
* whatever a class's own ``validate()`` finds (cross-field rules).

Missing keys take the field's default. Field lookups are cached per class, so decoding
a message costs little more than walking its values.

A :class:`Value` (a profile, a table row) is checked by the same rules whenever it is
made, in code as from data, so that an instance is valid wherever it travels: :func:`build`
hands its data to its constructor rather than checking it first, and takes an instance as
it is. A value may be written as a list of its fields in order (``as_list=True``), as a
profile is on the wire and in files. An :class:`enum.Enum` field takes one of its members'
values and holds the member.
"""

from __future__ import annotations

import dataclasses
import enum
import types
import typing
from typing import Any, ClassVar, TypeVar

T = TypeVar("T")


class SchemaError(ValueError):
    """A value is wrong. ``str(err)`` starts with the key path, e.g. ``optimizer.theta: ...``."""

    def __init__(self, path: str, message: str) -> None:
        self.path = path
        self.message = message
        super().__init__(f"{path}: {message}" if path else message)


def field(
    default: Any = dataclasses.MISSING,
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: tuple[Any, ...] | None = None,
    length: int | None = None,
    max_len: int | None = None,
    shown: bool = False,
    doc: str = "",
) -> Any:
    """A dataclass field with its rules.

    ``ge``/``gt``/``le``/``lt`` bound a number (each item's, for a list of numbers);
    ``choices`` lists the allowed values; ``length`` fixes a list's length; ``max_len``
    caps a string's characters or a list's items. ``shown``: a text people read (a string,
    or each string of a list), taken as :func:`shown_text` makes it, so no reader's terminal
    or page acts on it. ``doc`` states the unit and meaning. List and dict defaults are
    copied per instance.
    """
    meta = {"ge": ge, "gt": gt, "le": le, "lt": lt, "choices": choices, "length": length, "max_len": max_len, "shown": shown,
            "doc": doc}  # fmt: skip
    if isinstance(default, (list, dict)):
        template = default
        return dataclasses.field(default_factory=lambda: _deepcopy(template), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


#: what stands for a character no reader may be handed
UNSHOWN = "?"


def shown_text(text: str) -> str:
    """``text`` with every character a terminal or a page would act on rather than show as ``?``:
    control characters (escape sequences begin with ESC, a bell, a carriage return that
    overwrites the line), format characters (bidi overrides and isolates that reorder what
    follows, zero-width characters), separators other than the space, surrogates, private-use
    and unassigned code points: whatever ``str.isprintable`` refuses. Tab and newline become
    spaces. As long as ``text``, so a length checked before still holds."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else " " if c in "\t\n" else UNSHOWN for c in text)


def _deepcopy(value: Any) -> Any:
    if isinstance(value, list):
        return [_deepcopy(v) for v in value]
    if isinstance(value, dict):
        return {k: _deepcopy(v) for k, v in value.items()}
    return value


def describe(tp: Any) -> str:
    """A type in words, for error messages."""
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
        return f"a list of {describe(args[0])}" if args else "a list"
    if isinstance(tp, type) and issubclass(tp, Value) and tp._as_list:
        return f"a list of {len(dataclasses.fields(tp))} items"  # type: ignore[arg-type]
    if origin is dict or tp is dict or dataclasses.is_dataclass(tp):
        return "a mapping"
    if origin in (typing.Union, types.UnionType):
        return " or ".join("null" if a is type(None) else describe(a) for a in typing.get_args(tp))
    return str(tp)


def _short(value: Any) -> str:
    """``repr(value)`` cut to a readable length (an error must never echo a huge input)."""
    try:
        text = repr(value)
    except Exception:  # noqa: BLE001 - repr of a huge int raises ValueError
        text = f"<{type(value).__name__}>"
    return text if len(text) <= 80 else text[:77] + "..."


_RANGE_WORDS = {"ge": ">=", "gt": ">", "le": "<=", "lt": "<"}

#: A compiled check: ``(path, value, error) -> typed value``.
Checker = typing.Callable[[str, Any, type[SchemaError]], Any]


def _range_checker(meta: dict[str, Any]) -> typing.Callable[[str, Any, type[SchemaError]], None] | None:
    """A check of ``meta``'s number bounds, or None when it has none."""
    ge, gt, le, lt = (meta.get(k) for k in ("ge", "gt", "le", "lt"))
    if ge is None and gt is None and le is None and lt is None:
        return None

    def check_range(path: str, v: Any, error: type[SchemaError]) -> None:
        for key, bound, bad in (("ge", ge, ge is not None and not v >= ge), ("gt", gt, gt is not None and not v > gt),
                                ("le", le, le is not None and not v <= le), ("lt", lt, lt is not None and not v < lt)):  # fmt: skip
            if bad:
                raise error(path, f"expected a value {_RANGE_WORDS[key]} {bound:g}, got {_short(v)}")

    return check_range


def _compile(tp: Any, meta: dict[str, Any]) -> Checker:
    """The check of one declared type with its rules, built once per field."""
    rng = _range_checker(meta)
    choices = meta.get("choices")
    base = _compile_type(tp, meta, rng)
    if choices is None:
        return base

    def check_choice(path: str, value: Any, error: type[SchemaError]) -> Any:
        out = base(path, value, error)
        if out not in choices:
            raise error(path, f"expected one of {', '.join(map(repr, choices))}, got {_short(value)}")
        return out

    return check_choice


def _compile_type(tp: Any, meta: dict[str, Any], rng: Any) -> Checker:
    if tp is float:

        def check_float(path: str, value: Any, error: type[SchemaError]) -> Any:
            t = type(value)
            if t is float:
                out = value
            elif t is int:
                try:
                    out = float(value)
                except OverflowError:
                    raise error(path, "expected a finite number, got an integer too large for a float") from None
            else:
                raise error(path, f"expected a number, got {_short(value)}")
            if out - out != 0.0:  # NaN or infinity
                raise error(path, f"expected a finite number, got {_short(value)}")
            if rng is not None:
                rng(path, out, error)
            return out

        return check_float
    if tp is int:

        def check_int(path: str, value: Any, error: type[SchemaError]) -> Any:
            if type(value) is not int:
                raise error(path, f"expected an integer, got {_short(value)}")
            if rng is not None:
                rng(path, value, error)
            return value

        return check_int
    if tp is bool:

        def check_bool(path: str, value: Any, error: type[SchemaError]) -> Any:
            if type(value) is not bool:
                raise error(path, f"expected true or false, got {_short(value)}")
            return value

        return check_bool
    if tp is str:
        cap = meta.get("max_len")
        shown = bool(meta.get("shown"))

        def check_str(path: str, value: Any, error: type[SchemaError]) -> Any:
            if type(value) is not str:
                raise error(path, f"expected a string, got {_short(value)}")
            if cap is not None and len(value) > cap:
                raise error(path, f"expected at most {cap} characters, got {len(value)}")
            return shown_text(value) if shown else value

        return check_str
    if tp is Any:
        return lambda path, value, error: value
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return _compile_enum(tp)
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return _compile_optional(tp, meta)
    if dataclasses.is_dataclass(tp):
        return lambda path, value, error: build(tp, value, path, error)  # type: ignore[arg-type]
    if origin in (list, tuple):
        return _compile_list(tp, origin, meta)
    if origin is dict or tp is dict:
        return _compile_dict(tp, meta)
    raise TypeError(f"unsupported schema type {tp!r}")  # a programming error in a declaration


def _compile_enum(tp: type[enum.Enum]) -> Checker:
    members = {m.value: m for m in tp}
    words = ", ".join(map(repr, members))

    def check_enum(path: str, value: Any, error: type[SchemaError]) -> Any:
        if isinstance(value, tp):
            return value
        member = members.get(value) if type(value) is str else None
        if member is None:
            raise error(path, f"expected one of {words}, got {_short(value)}")
        return member

    return check_enum


def _compile_optional(tp: Any, meta: dict[str, Any]) -> Checker:
    args = typing.get_args(tp)
    nullable = type(None) in args
    inner_types = [a for a in args if a is not type(None)]
    if len(inner_types) != 1:
        raise TypeError(f"unsupported union {tp!r}: only X | None")
    inner = _compile(inner_types[0], meta)
    words = describe(tp)

    def check_optional(path: str, value: Any, error: type[SchemaError]) -> Any:
        if value is None:
            if nullable:
                return None
            raise error(path, f"expected {words}, got null")
        return inner(path, value, error)

    return check_optional


def _compile_list(tp: Any, origin: Any, meta: dict[str, Any]) -> Checker:
    n, cap = meta.get("length"), meta.get("max_len")
    args = typing.get_args(tp)
    words = describe(tp)
    inner_meta = {k: v for k, v in meta.items() if k not in ("length", "max_len", "choices")}
    item = None if not args or args[0] is Any else _compile(args[0], inner_meta)

    def check_list(path: str, value: Any, error: type[SchemaError]) -> Any:
        if not isinstance(value, (list, tuple)):
            raise error(path, f"expected {words}, got {_short(value)}")
        if n is not None and len(value) != n:
            raise error(path, f"expected a list of {n} items, got {len(value)}")
        if cap is not None and len(value) > cap:
            raise error(path, f"expected at most {cap} items, got {len(value)}")
        if item is None:
            return list(value)
        items = [item(f"{path}[{i}]", v, error) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items

    return check_list


def _compile_dict(tp: Any, meta: dict[str, Any]) -> Checker:
    cap = meta.get("max_len")
    ktype, vtype = typing.get_args(tp) or (str, Any)
    key_check = _compile(ktype, {})
    value_check = None if vtype is Any else _compile(vtype, {k: v for k, v in meta.items() if k != "max_len"})

    def check_dict(path: str, value: Any, error: type[SchemaError]) -> Any:
        if not isinstance(value, dict):
            raise error(path, f"expected a mapping, got {_short(value)}")
        if cap is not None and len(value) > cap:
            raise error(path, f"expected at most {cap} entries, got {len(value)}")
        out = {}
        for k, v in value.items():
            key = key_check(f"{path}.{k}", k, error)
            out[key] = v if value_check is None else value_check(f"{path}.{k}", v, error)
        return out

    return check_dict


@dataclasses.dataclass(frozen=True)
class _Field:
    name: str
    check: Checker
    required: bool


_FIELDS: dict[type, tuple[dict[str, _Field], str]] = {}


def _fields_of(cls: type) -> tuple[dict[str, _Field], str]:
    """The class's fields with their compiled checks (cached), and their names in words."""
    got = _FIELDS.get(cls)
    if got is None:
        hints = typing.get_type_hints(cls)
        out = {}
        for f in dataclasses.fields(cls):
            if not f.init:
                continue
            required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
            out[f.name] = _Field(f.name, _compile(hints[f.name], dict(f.metadata)), required)
        got = (out, ", ".join(sorted(out)))
        _FIELDS[cls] = got
    return got


def convert(path: str, tp: Any, value: Any, meta: dict[str, Any], error: type[SchemaError] = SchemaError) -> Any:
    """Check one ``value`` against the type ``tp`` and the rules ``meta``; return it typed."""
    return _compile(tp, meta)(path, value, error)


def _join(path: str, inner: str) -> str:
    return f"{path}.{inner}" if path and inner else (inner or path)


def build(cls: type[T], data: Any, path: str = "", error: type[SchemaError] = SchemaError) -> T:
    """Build the dataclass ``cls`` from a mapping; raise ``error`` (a :class:`SchemaError`) on any problem."""
    if isinstance(cls, type) and issubclass(cls, Value):
        return typing.cast(T, _build_value(cls, data, path, error))
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise error(path, f"expected a mapping, got {_short(data)}")
    fields, known = _fields_of(cls)
    for key in data:
        if key not in fields:
            where = f"{path}.{key}" if path else str(key)
            raise error(where, f"unknown key (known keys: {known})")
    kwargs = {}
    for name, f in fields.items():
        if name in data:
            kwargs[name] = f.check(f"{path}.{name}" if path else name, data[name], error)
        elif f.required:
            raise error(f"{path}.{name}" if path else name, "required key is missing")
    obj = cls(**kwargs)
    validate = getattr(obj, "validate", None)
    if validate is not None:
        try:
            validate()
        except SchemaError as err:
            where = f"{path}.{err.path}" if path and err.path else (err.path or path)
            raise error(where, err.message) from None
    return obj


def _build_value(cls: type[Value], data: Any, path: str, error: type[SchemaError]) -> Value:
    """A :class:`Value` from its data: its constructor checks it; a problem is reported under ``path`` as ``error``."""
    if isinstance(data, cls):
        return data
    fields, known = _fields_of(cls)
    if cls._as_list:
        names = list(fields)
        if not isinstance(data, (list, tuple)) or len(data) != len(names):
            want = f"expected a list of {len(names)} items [{', '.join(names)}]"
            if not isinstance(data, (list, tuple)):
                raise error(path, f"{want}, got {_short(data)}")
            missing = names[len(data) :]
            raise error(path, f"{want}, got {len(data)}" + (f": {', '.join(missing)} missing" if missing else ""))
        kwargs = dict(zip(names, data))
    else:
        if not isinstance(data, dict):
            raise error(path, f"expected a mapping, got {_short(data)}")
        for key in data:
            if key not in fields:
                raise error(_join(path, str(key)), f"unknown key (known keys: {known})")
        for name, f in fields.items():
            if f.required and name not in data:
                raise error(_join(path, name), "required key is missing")
        kwargs = data
    try:
        return cls(**kwargs)
    except SchemaError as err:
        raise error(_join(path, err.path), err.message) from None


class Value:
    """Base of a frozen dataclass checked by its fields' rules and its ``validate()`` whenever it
    is made (``SchemaError`` naming the field), so that no instance of it is ever invalid.

    ``class Profile(Value, as_list=True)`` is written as the list of its fields in order.
    """

    __slots__ = ()
    _as_list: ClassVar[bool] = False

    def __init_subclass__(cls, as_list: bool = False, **kw: Any) -> None:
        super().__init_subclass__(**kw)
        cls._as_list = as_list

    def __post_init__(self) -> None:
        cls = type(self)
        checks = _VALUE_CHECKS.get(cls)
        if checks is None:
            checks = _VALUE_CHECKS[cls] = tuple((name, f.check) for name, f in _fields_of(cls)[0].items())
        values = self.__dict__
        for name, check in checks:
            raw = values[name]
            out = check(name, raw, SchemaError)
            if out is not raw:
                values[name] = out  # the frozen instance is still being made: int -> float, list -> value
        validate = getattr(self, "validate", None)
        if validate is not None:
            validate()


_VALUE_CHECKS: dict[type, tuple[tuple[str, Checker], ...]] = {}


def check(obj: T, error: type[SchemaError] = SchemaError) -> T:
    """Validate an object made in code (not decoded from data) by the same rules; returns a checked copy."""
    return build(type(obj), to_dict(obj), "", error)


def to_dict(obj: Any) -> Any:
    """The plain-data form of a schema object (the inverse of :func:`build`)."""
    if isinstance(obj, Value) and obj._as_list:
        return [to_dict(getattr(obj, name)) for name in _fields_of(type(obj))[0]]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj

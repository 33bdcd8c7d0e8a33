"""The one validation engine (exo_protocol.schema) as config and wire use it: exact types, bounds, paths."""

import enum
from dataclasses import dataclass

import pytest

from exo_protocol import schema, wire
from exo_protocol.config_loader import ConfigError, build
from exo_protocol.schema import SchemaError, field


@dataclass(frozen=True)
class Inner:
    speed: float = field(1.0, gt=0, le=3.0)
    tags: list[str] = field([], max_len=2)


@dataclass(frozen=True)
class Outer:
    count: int = field(0, ge=0)
    flag: bool = False
    name: str = field("x", max_len=5)
    mode: str = field("a", choices=("a", "b"))
    inner: Inner = field(Inner())
    rows: list[Inner] = field([], max_len=3)
    maybe: float | None = None
    pair: list[float] = field([0.0, 1.0], length=2, ge=0)

    def validate(self) -> None:
        if self.pair[0] > self.pair[1]:
            raise SchemaError("pair", "expected [low, high]")


@pytest.mark.parametrize(
    ("data", "path", "why"),
    [
        ({"count": True}, "count", "expected an integer"),
        ({"count": 1.0}, "count", "expected an integer"),
        ({"count": "1"}, "count", "expected an integer"),
        ({"count": -1}, "count", "expected a value >= 0"),
        ({"flag": 1}, "flag", "expected true or false"),
        ({"name": 5}, "name", "expected a string"),
        ({"name": "toolong"}, "name", "expected at most 5 characters"),
        ({"mode": "c"}, "mode", "expected one of 'a', 'b'"),
        ({"inner": {"speed": 0}}, "inner.speed", "expected a value > 0"),
        ({"inner": {"speed": True}}, "inner.speed", "expected a number"),
        ({"inner": {"speed": float("nan")}}, "inner.speed", "expected a finite number"),
        ({"inner": {"speed": 10**400}}, "inner.speed", "expected a finite number, got an integer too large"),
        ({"inner": {"tags": ["a", "b", "c"]}}, "inner.tags", "expected at most 2 items"),
        ({"inner": {"tags": [1]}}, r"inner.tags\[0\]", "expected a string"),
        ({"inner": {"typo": 1}}, "inner.typo", "unknown key"),
        ({"inner": []}, "inner", "expected a mapping"),
        ({"rows": [{}, {}, {}, {}]}, "rows", "expected at most 3 items"),
        ({"rows": [{}, {"speed": -1}]}, r"rows\[1\].speed", "expected a value > 0"),
        ({"maybe": "x"}, "maybe", "expected a number"),
        ({"pair": [1.0]}, "pair", "expected a list of 2 items"),
        ({"pair": [-1.0, 1.0]}, r"pair\[0\]", "expected a value >= 0"),
        ({"pair": [2.0, 1.0]}, "pair", r"expected \[low, high\]"),
    ],
)
def test_every_rule_refuses_with_the_path(data, path, why):
    with pytest.raises(SchemaError, match=f"^root.{path}: {why}"):
        schema.build(Outer, data, "root")


def test_defaults_fill_what_is_missing_and_types_come_out_exact():
    obj = schema.build(Outer, {"count": 3, "maybe": None, "rows": [{"speed": 2}]})
    assert obj.count == 3 and obj.maybe is None and obj.inner == Inner()
    assert isinstance(obj.rows[0], Inner) and obj.rows[0].speed == 2.0 and type(obj.rows[0].speed) is float
    assert schema.to_dict(obj)["rows"] == [{"speed": 2.0, "tags": []}]
    assert schema.build(Outer, schema.to_dict(obj)) == obj


def test_the_caller_names_the_error_class():
    with pytest.raises(ConfigError, match="^count: expected an integer"):
        build(Outer, {"count": 0.5})
    with pytest.raises(wire.ProtocolError):
        schema.build(Outer, {"count": 0.5}, "m", wire.ProtocolError)


def test_an_error_never_echoes_a_huge_input():
    with pytest.raises(SchemaError) as err:
        schema.build(Outer, {"name": ["x" * 100_000]})
    assert len(str(err.value)) < 200
    with pytest.raises(SchemaError) as err:
        schema.build(Outer, {"count": -(10**5000)})
    assert len(str(err.value)) < 200


def test_check_validates_an_object_made_in_code():
    assert schema.check(Outer(count=2)) == Outer(count=2)
    with pytest.raises(SchemaError, match="name: expected at most 5"):
        schema.check(Outer(name="much too long"))


@pytest.mark.parametrize("version", [True, 2.0, "2", 1, 3, None, [2]])
def test_the_wire_version_is_exactly_the_integer_2(version):
    raw = b'{"v": %s, "type": "table_get"}' % (b"null" if version is None else repr(version).lower().replace("'", '"').encode())
    with pytest.raises(wire.ProtocolError, match="^v: protocol version"):
        wire.decode(raw)


def test_deep_nesting_and_huge_integers_are_refusals_not_tracebacks():
    deep = b'{"v": 2, "type": "estop", "reason": ' + b"[" * 100_000 + b"]" * 100_000 + b"}"
    with pytest.raises(wire.ProtocolError, match="nested too deeply"):
        wire.decode(deep)
    with pytest.raises(wire.ProtocolError, match="table_set.speed_mps: expected a finite number"):
        wire.decode(b'{"v": 2, "type": "table_set", "speed_mps": 1' + b"0" * 400 + b', "params": [1,2,3,4,5,6]}')
    with pytest.raises(wire.ProtocolError, match="not a JSON message"):
        wire.decode(b'{"v": 2, "type": "vote", "session_id": 1' + b"0" * 5000 + b"}")


def test_encode_refuses_what_decode_would_refuse():
    with pytest.raises(wire.ProtocolError, match="estop.reason: expected at most"):
        wire.encode(wire.EStop(reason="x" * 10_000))
    with pytest.raises(wire.ProtocolError, match="apply.params: a trial needs"):
        wire.encode(wire.Apply(mode="trial"))


@dataclass(frozen=True)
class Point(schema.Value, as_list=True):
    x: float = field(ge=0, doc="m")
    y: float = field(doc="m")

    def validate(self) -> None:
        if self.y < self.x:
            raise SchemaError("y", "expected y >= x")


class Colour(enum.StrEnum):
    RED = "red"
    BLUE = "blue"


@dataclass(frozen=True)
class Holder:
    at: Point = field()
    colour: Colour = field(Colour.RED)


def test_a_value_is_checked_whenever_it_is_made_and_is_written_as_the_list_of_its_fields():
    with pytest.raises(SchemaError, match="^x: expected a value >= 0"):
        Point(-1.0, 2.0)
    with pytest.raises(SchemaError, match="^y: expected y >= x"):
        Point(3.0, 2.0)
    p = Point(1, 2)
    assert type(p.x) is float
    h = build(Holder, {"at": [1, 2], "colour": "blue"})
    assert h.at == p and h.colour is Colour.BLUE
    assert schema.to_dict(h) == {"at": [1.0, 2.0], "colour": "blue"}
    assert build(Holder, {"at": p}).at is p  # a value made already is taken as it is
    for data, path, why in (
        ({"at": [1]}, "at", "expected a list of 2 items [x, y], got 1: y missing"),
        ({"at": {"x": 1, "y": 2}}, "at", "expected a list of 2 items [x, y], got {"),
        ({"at": [3, 2]}, "at.y", "expected y >= x"),
        ({"at": [1, True]}, "at.y", "expected a number"),
        ({"at": [1, 2], "colour": "green"}, "colour", "expected one of 'red', 'blue'"),
    ):
        with pytest.raises(ConfigError) as err:
            build(Holder, data)
        assert err.value.path == path and why in err.value.message, str(err.value)

"""A profile and a table row are checked once, when made, by the one engine; the wire carries them
as they are."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from exo_protocol import schema, wire
from exo_protocol.config_loader import ConfigError
from exo_protocol.profile import Profile, TableRow
from exo_protocol.schema import SchemaError

GOOD = [15.0, 5.0, 37.0, 1.0, 65.0, -9.0]


@pytest.mark.parametrize(
    ("values", "path", "why"),
    [
        ([30, 5, 20, 1, 65, -9], "a2", "knot times must be strictly increasing"),  # a2 before a1
        ([15, 5, 37, 1, 30, -9], "a3", "knot times must be strictly increasing"),  # a3 before a2
        ([0, 5, 37, 1, 65, -9], "a1", "knot times must be strictly increasing"),  # the maximum at the gait event
        ([15, 5, 37, 1, 100, -9], "a3", "knot times must be strictly increasing"),  # the minimum at the cycle's end
        ([15, 5, 15, 1, 65, -9], "a2", "knot times must be strictly increasing"),  # two knots at one time
        ([15, math.nan, 37, 1, 65, -9], "b1", "expected a finite number"),
        ([15, 5, 37, 1, 65, math.inf], "b3", "expected a finite number"),
        ([math.nan, 5, 37, 1, 65, -9], "a1", "expected a finite number"),
        ([15, True, 37, 1, 65, -9], "b1", "expected a number"),
        ([15, "5", 37, 1, 65, -9], "b1", "expected a number"),
        ([15, 5, 37, 1, 65], "", "expected a list of 6 items [a1, b1, a2, b2, a3, b3], got 5: b3 missing"),
        ([15, 5, 37], "", "got 3: b2, a3, b3 missing"),
        ([15, 5, 37, 1, 65, -9, 0], "", "expected a list of 6 items [a1, b1, a2, b2, a3, b3], got 7"),
        ({"a1": 15}, "", "expected a list of 6 items"),
    ],
)
def test_a_bad_profile_is_refused_as_it_is_made_naming_the_field(values, path, why):
    with pytest.raises(SchemaError) as err:
        Profile.of(values)
    assert err.value.path == path and why in err.value.message, str(err.value)


def test_a_profile_made_in_code_is_checked_the_same_way():
    with pytest.raises(SchemaError, match="^a3: knot times") as err:
        Profile(15.0, 5.0, 37.0, 1.0, 20.0, -9.0)
    assert isinstance(err.value, ValueError)
    with pytest.raises(SchemaError, match="^b2: expected a finite number"):
        Profile(15.0, 5.0, 37.0, math.nan, 65.0, -9.0)
    p = Profile(15, 5, 37, 1, 65, -9)
    assert all(type(v) is float for v in p) and list(p) == GOOD and p[4] == 65.0
    with pytest.raises(AttributeError):
        p.a1 = 3.0  # type: ignore[misc]
    assert Profile.of(np.array(GOOD)) == p == Profile.of(tuple(np.float32(v) for v in GOOD))
    assert np.asarray([p, p]).shape == (2, 6)


def test_a_row_is_checked_as_it_is_made_and_its_profile_with_it():
    row = TableRow(1.0, GOOD)
    assert row.params == Profile.of(GOOD) and row == TableRow(1, Profile.of(GOOD))
    with pytest.raises(SchemaError, match=r"^speed_mps: expected a value <= 2\.5"):
        TableRow(5.0, Profile.of(GOOD))
    with pytest.raises(SchemaError, match=r"^params\.a2: knot times"):
        TableRow(1.0, [40, 5, 37, 1, 65, -9])
    rows = [{"speed_mps": 0.6, "params": GOOD}, {"speed_mps": 1.0, "params": [15, math.nan, 37, 1, 65, -9]}]
    with pytest.raises(ConfigError, match=r"^rows\[1\]\.params\.b1: expected a finite number"):
        schema.convert("rows", list[TableRow], rows, {}, ConfigError)


def test_the_wire_carries_profiles_as_the_list_of_six_and_decodes_them_into_profiles():
    msg = wire.Apply(mode="trial", params=Profile.of(GOOD), label="A")
    raw = wire.encode(msg)
    assert json.loads(raw)["params"] == GOOD
    back = wire.decode_as(raw, wire.Apply)
    assert back == msg and isinstance(back.params, Profile)
    bad = json.dumps({"v": 2, "type": "apply", "mode": "trial", "params": [30, 5, 20, 1, 65, -9]}).encode()
    with pytest.raises(wire.ProtocolError, match=r"^apply\.params\.a2: knot times must be strictly increasing"):
        wire.decode(bad)
    table = wire.Table(rows=[TableRow(0.6, GOOD), TableRow(1.0, Profile(12, 4, 35, 1, 60, -8))], wearer="kim")
    again = wire.decode_as(wire.encode(table), wire.Table)
    assert again == table and all(isinstance(r, TableRow) and isinstance(r.params, Profile) for r in again.rows)
    with pytest.raises(wire.ProtocolError, match=r"^table_set\.rows\[0\]\.speed_mps: expected a value >= 0\.1"):
        wire.decode(json.dumps({"v": 2, "type": "table_set", "rows": [{"speed_mps": 0.0, "params": GOOD}]}).encode())

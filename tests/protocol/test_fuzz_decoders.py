"""Every decoder, driven with generated hostile input: a message or a refusal, never anything else."""

from __future__ import annotations

import json
import unicodedata
from dataclasses import fields

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from exo_daemon.settings import ExoConfig
from exo_pbbo.settings import PbBOConfig
from exo_protocol import wire
from exo_protocol.config_loader import ConfigError, build, parse_yaml

JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(10**30), max_value=10**30)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=40),
    lambda children: st.lists(children, max_size=6) | st.dictionaries(st.text(max_size=12), children, max_size=6),
    max_leaves=30,
)
MESSAGES = list(wire._REGISTRY.values())


def _field_names(cls: type) -> list[str]:
    return [f.name for f in fields(cls)]


@st.composite
def near_valid(draw: st.DrawFn) -> bytes:
    """A message of a real type whose fields are real names with hostile values (the likely attack)."""
    cls = draw(st.sampled_from(MESSAGES))
    names = _field_names(cls)
    body = {name: draw(JSON) for name in draw(st.lists(st.sampled_from(names), unique=True, max_size=len(names)))} if names else {}
    data = {"v": draw(st.sampled_from([1, 1, 1, True, 1.0, "1", 2])), "type": cls.TYPE} | body
    return json.dumps(data).encode()


HOSTILE = (
    st.binary(max_size=400)
    | near_valid()
    | JSON.map(lambda v: json.dumps(v).encode())
    | st.sampled_from(
        [
            b'{"v": 2, "type": "estop", "reason": ' + b"[" * 5000 + b"]" * 5000 + b"}",
            b'{"v": 2, "type": "vote", "vote_id": "a", "session_id": 1' + b"0" * 400 + b', "iteration": 0, "choice": "A"}',
            b'{"v": 2, "type": "table_set", "speed_mps": 1e999, "params": [1,2,3,4,5,6]}',
            b'{"v": 2, "type": "apply", "mode": "trial", "params": [NaN, 1, 2, 3, 4, 5]}',
            b"\xff\xfe\x00garbage",
            b"",
            b"null",
        ]
    )
)


@pytest.mark.slow
@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(payload=HOSTILE)
def test_wire_decode_gives_a_message_or_a_protocol_error(payload):
    try:
        msg = wire.decode(payload)
    except wire.ProtocolError as err:
        assert str(err) and len(str(err)) < 2000
        return
    assert isinstance(msg, wire.Message)
    wire.encode(msg)  # what decodes also encodes: the same rules both ways


@settings(max_examples=300, deadline=None)
@given(payload=HOSTILE, cls=st.sampled_from(MESSAGES))
def test_every_message_class_refuses_with_a_protocol_error(payload, cls):
    try:
        msg = wire.decode_as(payload, cls)
    except wire.ProtocolError:
        return
    assert isinstance(msg, cls)


YAML_TEXT = st.one_of(
    st.text(max_size=200),
    JSON.map(lambda v: yaml.safe_dump(v)),
    st.dictionaries(st.sampled_from(["control", "can", "safety", "actuator", "gait", "network", "optimizer", "protocol", "x"]), JSON).map(
        lambda d: yaml.safe_dump(d)
    ),
    st.sampled_from(["a: 1\na: 2\n", "control: {kp: 1, kp: 2}\n", "[" * 200, "!!python/object:os.system {}\n", "&a [*a]\n"]),
)


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(text=YAML_TEXT, cls=st.sampled_from([ExoConfig, PbBOConfig]))
def test_config_loading_gives_a_config_or_a_config_error(text, cls):
    try:
        obj = build(cls, parse_yaml(text, "fuzz.yaml"))
    except ConfigError as err:
        assert str(err)
        return
    assert isinstance(obj, cls)


#: names as people type them: letters with and without combining accents, other scripts, case, spaces, '/'
NAME_CHARS = st.sampled_from("aAeEiIkKmMzZßſıİσςΣ \u0301\u0308\u030a/\u00e9\u00c9\u212b\u00c5\ufb01Ωω\u2126\u0130ǅǄǆ") | st.characters()
NAMES = st.text(NAME_CHARS, max_size=70)


@settings(max_examples=400, deadline=None)
@given(name=NAMES, kind=st.sampled_from(["wearer_select", "table_get", "table_set"]))
def test_a_wearer_name_on_the_wire_is_a_checked_name_or_a_refusal_saying_why(name, kind):
    body = {"v": wire.PROTOCOL_VERSION, "type": kind, "wearer": name}
    if kind == "table_set":
        body |= {"speed_mps": 1.0, "params": [15, 5, 37, 1, 65, -9]}
    try:
        msg = wire.decode(json.dumps(body).encode())
    except wire.ProtocolError as err:
        assert str(err).startswith(f"{kind}.wearer: "), err
        return
    assert isinstance(msg, (wire.WearerSelect, wire.TableGet, wire.TableSet))
    assert wire.wearer_problem(msg.wearer) is None
    stored = wire.wearer_name(msg.wearer)
    assert len(stored) <= wire.MAX_ID and "/" not in stored and stored.isprintable() and stored == stored.strip()
    # one wearer whatever the form it is typed in
    for variant in (unicodedata.normalize("NFD", name), name.upper(), name.lower(), name.casefold(), stored):
        assert wire.wearer_key(variant) == wire.wearer_key(name)
    assert wire.wearer_key(wire.wearer_key(name)) == wire.wearer_key(name)

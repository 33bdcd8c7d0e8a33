"""``exo protocol run`` as a process against a daemon over Zenoh: a take-over of its lease ends the
condition under way as interrupted with one line; a condition a killed run left running is
closed by the next run, which says so; a protocol file is either refused naming the key or
runs (fuzzed: what the file check accepts, the marks and the panel's state accept too)."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from exo_pbbo.session.protocol_cli import ProtocolFile
from exo_pbbo.session.store import SessionStore
from exo_protocol import schema, wire
from exo_protocol.config_loader import ConfigError, load_yaml
from exo_protocol.zenoh_session import close_session, open_zenoh
from tests.helpers import ExoProc, wait_for


def _protocol(path: Path, *conditions: tuple[str, str, float]) -> Path:
    path.write_text(yaml.safe_dump({"speed_mps": 1.0, "conditions": [{"name": n, "mode": m, "duration_s": d} for n, m, d in conditions]}))
    return path


def _run(store: Path, protocol: Path, endpoint: str) -> ExoProc:
    return ExoProc("protocol", "run", "--wearer", "kim", "--protocol", str(protocol), "--store", str(store), "--connect", endpoint,
                   "--no-prompt", "--every", "1")  # fmt: skip


def _outcomes(store: Path) -> list[tuple[str, str]]:
    with SessionStore(store) as s:
        return [(c["name"], c["outcome"]) for c in s.conditions("kim")]


@pytest.mark.slow
def test_a_take_over_interrupts_the_condition_and_a_killed_runs_condition_is_closed_next_time(daemon, endpoint, tmp_path):
    store = tmp_path / "s.db"
    with SessionStore(store) as s:
        s.add_wearer("kim")
    long = _protocol(tmp_path / "long.yaml", ("Assist On", "table", 600))
    # a forged (or clinician's) take-over: the run says so in one line, the condition is closed
    run = _run(store, long, endpoint)
    try:
        wait_for(lambda: "s left" in run.text(), timeout=60, what="the condition under way")
        z = open_zenoh("peer", [], [endpoint], False, 3000, None)
        try:
            take = wire.LeaseRequest(op="acquire", holder="forger", wearer="kim", session_id=0, take_over=True)
            replies = [wire.decode(r.ok.payload.to_bytes()) for r in z.get(wire.keys("exo1").lease, payload=wire.encode(take)) if r.ok]
            assert replies and all(isinstance(r, wire.Reply) and r.ok for r in replies), replies
        finally:
            close_session(z, [])
        rc = run.wait(60)
    finally:
        run.stop()
    assert rc == 4, run.text()
    assert "Traceback" not in run.text() and "LeaseLost" not in run.text(), run.text()
    assert "error: the protocol no longer holds the exo" in run.text() and "'Assist On' is marked interrupted" in run.text()
    assert _outcomes(store) == [("Assist On", "interrupted")]
    daemon.node.commands.lease._lease = None  # the forger is gone: its lease would expire by itself

    # kill -9 mid-condition: left running; the next run closes it and says which
    run = _run(store, long, endpoint)
    try:
        wait_for(lambda: "s left" in run.text(), timeout=60, what="the condition under way")
        run.p.send_signal(signal.SIGKILL)
        run.wait(10)
    finally:
        run.stop()
    assert _outcomes(store)[-1] == ("Assist On", "running")
    daemon.node.commands.lease._lease = None  # the killed run's lease, expired
    short = _run(store, _protocol(tmp_path / "short.yaml", ("Assist Off", "transparent", 1)), endpoint)
    try:
        rc = short.wait(60)
    finally:
        short.stop()
    assert rc == 0, short.text()
    assert "note: condition 'Assist On'" in short.text() and "closed as interrupted" in short.text(), short.text()
    assert _outcomes(store) == [("Assist On", "interrupted"), ("Assist On", "interrupted"), ("Assist Off", "done")]


@pytest.mark.parametrize("name", ["   ", "No\nExo"])
def test_a_blank_or_unprintable_condition_name_is_refused_by_the_file_check(tmp_path, name):
    p = _protocol(tmp_path / "p.yaml", (name, "table", 60))
    run = ExoProc("protocol", "run", "--wearer", "kim", "--protocol", str(p), "--store", str(tmp_path / "s.db"), "--no-prompt")
    assert run.wait(60) == 2
    out = run.text()
    assert out.startswith("config error: p.yaml: conditions[0].name") and len(out.splitlines()) == 1, out
    twice = _protocol(tmp_path / "t.yaml", ("On", "table", 60), ("on ", "off", 60))
    with pytest.raises(ConfigError, match=r"conditions\[1\]\.name.*named twice"):
        load_yaml(ProtocolFile, twice)


NAMES = st.one_of(st.text(max_size=70), st.sampled_from(["No Exo", " ", "", "\u00a0", "é", "\x00", "a" * 64, "a" * 65]))
CONDITION = st.fixed_dictionaries(
    {},
    optional={
        "name": NAMES | st.integers() | st.none(),
        "mode": st.sampled_from(["none", "transparent", "table", "off", "on", ""]) | st.integers(),
        "duration_s": st.floats(allow_nan=True, allow_infinity=True) | st.integers(-5, 10**6) | st.text(max_size=5),
        "speed_mps": st.none() | st.floats(allow_nan=True, allow_infinity=True),
        "extra": st.integers(),
    },
)
PROTOCOL = st.one_of(
    st.fixed_dictionaries(
        {}, optional={"conditions": st.lists(CONDITION, max_size=4) | st.text(max_size=5), "speed_mps": st.none() | st.floats()}
    ).map(yaml.safe_dump),
    st.text(max_size=100),
    st.sampled_from(["", "# nothing\n", "conditions: []\n", "[1, 2]\n", "conditions: {a: 1}\n", "conditions:\n  - name: x\n    name: y\n"]),
)


@settings(max_examples=200, deadline=None)
@given(text=PROTOCOL)
def test_a_protocol_file_is_refused_naming_the_key_or_every_condition_can_run(text, tmp_path_factory):
    p = tmp_path_factory.mktemp("fuzz") / "protocol.yaml"
    p.write_text(text)
    try:
        proto = load_yaml(ProtocolFile, p)
    except ConfigError as err:
        assert "protocol.yaml" in str(err), str(err)
        return
    assert proto.conditions
    for i, c in enumerate(proto.conditions):
        speed = c.speed_mps if c.speed_mps is not None else proto.speed_mps
        for edge in ("start", "end"):
            schema.check(wire.ConditionMark(condition=c.name, edge=edge, t_wall=time.time(), wearer="kim", speed_mps=speed,
                                            planned_s=c.duration_s), wire.ProtocolError)  # fmt: skip
        state = wire.ProtocolState(wearer="kim", index=i, total=len(proto.conditions), condition=c.name, mode=c.mode,
                                   duration_s=c.duration_s, remaining_s=c.duration_s, phase="running", speed_mps=speed)  # fmt: skip
        wire.decode_as(wire.encode(state), wire.ProtocolState)

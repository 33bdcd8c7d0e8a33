"""Protocol days: ``exo protocol run`` walks every condition at each speed, in the order the seed
draws for the wearer, with counted-down rests; the run, its seed and its plan are in the store,
the marks on Zenoh and in a laptop recording. Run as a process on the simulated exo, kept
short by its settings (1 s conditions, 1 s rests); a bad setting is refused naming the key."""

from __future__ import annotations

import re
import sqlite3
from pathlib import Path

import pytest
import yaml
import zenoh

from exo_pbbo.session.protocol_plan import ConditionSpec, ProtocolFile, plan, total_s, walking_s, wearer_seed
from exo_pbbo.session.store import SessionStore
from exo_protocol import wire
from exo_protocol.config_loader import ConfigError, load_yaml
from exo_protocol.recording import channels as ch
from exo_protocol.recording.reader import read_topics
from exo_protocol.recording.recorder import Recorder
from exo_protocol.recording.zenoh_recorder import ZenohRecorder
from tests.helpers import ExoProc, wait_for

ROOT = Path(__file__).resolve().parents[2]
DAY = {
    "speeds_mps": [0.8, 1.2],
    "speed_order": "fixed",
    "condition_order": "randomized",
    "seed": 5,
    "rest_s": 1,
    "block_rest_s": 1,
    "conditions": [{"name": "Assist Off", "mode": "transparent", "duration_s": 1}, {"name": "Assist On", "mode": "table", "duration_s": 1},
                   {"name": "Off", "mode": "off", "duration_s": 1}],
}  # fmt: skip


def _file(path: Path, **changes: object) -> Path:
    path.write_text(yaml.safe_dump(DAY | changes))
    return path


def test_a_seed_gives_each_wearer_an_order_of_their_own_and_the_same_one_every_time():
    p = ProtocolFile(conditions=[ConditionSpec(n, "table", 300) for n in ("No Exo", "Assist Off", "Assist On")],
                     speeds_mps=[0.6, 1.0, 1.4], condition_order="randomized", seed=20261223, rest_s=120, block_rest_s=300)  # fmt: skip
    orders = {w: [s.name for s in plan(p, wearer_seed(20261223, w))] for w in ("AB01", "AB02", "AB03", "AB04", "AB05")}
    assert len({tuple(o) for o in orders.values()}) > 1  # not one order for everyone
    assert (
        orders["AB01"]
        == [s.name for s in plan(p, wearer_seed(20261223, "AB01"))]
        == [s.name for s in plan(p, wearer_seed(20261223, "ab01 "))]
    )
    steps = plan(p, wearer_seed(20261223, "AB01"))
    assert [s.speed_mps for s in steps] == [0.6] * 3 + [1.0] * 3 + [1.4] * 3
    assert all(sorted(s.name for s in steps[b * 3 : b * 3 + 3]) == ["Assist Off", "Assist On", "No Exo"] for b in range(3))
    assert [s.rest_s for s in steps] == [0, 120, 120, 300, 120, 120, 300, 120, 120]
    assert walking_s(steps) == 2700 and total_s(steps) == 2700 + 6 * 120 + 2 * 300  # 67 min: under the paper's 2 h a day
    fixed = ProtocolFile(conditions=p.conditions, speeds_mps=[1.4, 0.6])
    assert [(s.name, s.speed_mps) for s in plan(fixed, 0)][:3] == [("No Exo", 1.4), ("Assist Off", 1.4), ("Assist On", 1.4)]


@pytest.mark.slow
def test_a_protocol_day_runs_every_condition_at_each_speed_with_rests_and_its_marks_everywhere(daemon, endpoint, tmp_path):
    store = tmp_path / "s.db"
    with SessionStore(store) as s:
        s.add_wearer("kim")
    day = _file(tmp_path / "day.yaml")
    expected = plan(load_yaml(ProtocolFile, day), wearer_seed(5, "kim"))
    rec = Recorder(tmp_path / "day.mcap").start()
    with ZenohRecorder(rec, "exo1", connect=[endpoint]) as zr:
        wait_for(lambda: zr.received["status"] > 2, 30, "the daemon's status over Zenoh")
        states: list[wire.ProtocolState] = []
        assert zr.session is not None

        def on_state(smp: zenoh.Sample) -> None:
            states.append(wire.decode_as(smp.payload.to_bytes(), wire.ProtocolState))

        sub = zr.session.declare_subscriber(wire.keys("exo1").protocol_state, on_state)
        run = ExoProc("protocol", "run", "--wearer", "kim", "--protocol", str(day), "--store", str(store), "--connect", endpoint,
                      "--no-prompt", "--every", "1")  # fmt: skip
        try:
            rc = run.wait(120)
        finally:
            run.stop()
        out = run.text()
        assert rc == 0, out
        wait_for(lambda: zr.received["condition"] >= 12, 20, "the twelve condition marks over Zenoh")
        sub.undeclare()
    rec.close()
    assert "Traceback" not in out
    seed = wearer_seed(5, "kim")
    assert f"conditions randomized, speeds fixed (seed {seed})" in out and f"protocol done: 6 conditions for kim (seed {seed})" in out
    assert out.count("rest 1 s (next: ") == 5 and "s left" in out, out
    # the panel's state: each rest counted down as "waiting" for the condition that follows it
    rests = [p for p in states if p.phase == "waiting" and p.message.startswith("rest: ")]
    assert {p.index for p in rests} == {1, 2, 3, 4, 5} and all(p.remaining_s <= 1.0 for p in rests), rests
    # the store: the run with its orders, seed and plan; each condition done at its speed, in the plan's order
    with SessionStore(store) as s:
        (r,) = s.protocol_runs("kim")
        conds = s.conditions("kim")
    assert (r["condition_order"], r["speed_order"], r["seed"], r["outcome"]) == ("randomized", "fixed", seed, "done")
    assert r["plan"] == [st.as_dict() for st in expected]
    assert [(c["name"], c["speed_mps"], c["outcome"], c["run_id"]) for c in conds] == [
        (st.name, st.speed_mps, "done", r["id"]) for st in expected
    ]
    # the recording: start and end of each, in order, labelled with the position and the seed; and on the Log channel
    data, st = read_topics(tmp_path / "day.mcap", {ch.CONDITIONS.topic, ch.LOG.topic})
    assert st.complete
    marks = [(m["condition"], m["edge"], m["speed_mps"]) for m in data[ch.CONDITIONS.topic]]
    assert marks == [(x.name, edge, x.speed_mps) for x in expected for edge in ("start", "end")]
    assert data[ch.CONDITIONS.topic][0]["label"] == f"1 of 6, seed {seed}"
    assert sum(1 for line in data[ch.LOG.topic] if line["message"].startswith("condition ")) == 12


def test_a_bad_protocol_setting_is_refused_naming_the_key_and_nothing_is_stored(tmp_path):
    store = tmp_path / "s.db"
    with SessionStore(store) as s:
        s.add_wearer("kim")
    bad = (
        ("rest_s", -1, "rest_s: expected a value >= 0"),
        ("condition_order", "shuffled", "condition_order: expected one of"),
        ("speeds_mps", [1.0, 1.0], "speeds_mps[1]: 1 m/s is listed twice"),
        ("seed", -3, "seed: expected"),
    )
    for key, value, words in bad[2:]:  # as the command says it
        run = ExoProc("protocol", "run", "--wearer", "kim", "--protocol", str(_file(tmp_path / "bad.yaml", **{key: value})), "--store",
                      str(store), "--no-prompt")  # fmt: skip
        assert run.wait(60) == 2
        text = run.text()
        assert text.startswith(f"config error: bad.yaml: {words}") and len(text.splitlines()) == 1, text
    for key, value, words in bad[:2]:  # the same check, in-process
        with pytest.raises(ConfigError, match=re.escape(words)):
            load_yaml(ProtocolFile, _file(tmp_path / "bad.yaml", **{key: value}))
    with pytest.raises(ConfigError, match=r"conditions\[0\]\.speed_mps: a condition's own speed cannot be combined"):
        own = [{"name": "A", "mode": "table", "duration_s": 1, "speed_mps": 1.0}]
        load_yaml(ProtocolFile, _file(tmp_path / "bad.yaml", conditions=own))
    with sqlite3.connect(store) as db:
        assert db.execute("SELECT COUNT(*) FROM protocol_runs").fetchone() == (0,)
        assert db.execute("SELECT COUNT(*) FROM conditions").fetchone() == (0,)


def test_plan_prints_the_shipped_day_for_a_wearer_without_running_it(tmp_path):
    first = ExoProc("protocol", "run", "--wearer", "AB01", "--plan", "--store", str(tmp_path / "none.db"))
    assert first.wait(60) == 0, first.text()
    text = first.text()
    seed = wearer_seed(load_yaml(ProtocolFile, ROOT / "config" / "protocol.yaml").seed or 0, "AB01")
    assert text.startswith(f"plan: 9 conditions at 0.6, 1, 1.4 m/s; conditions randomized, speeds fixed (seed {seed})"), text
    assert "45.0 min walking, 67.0 min with rests" in text and text.count(" s rest") == 8
    again = ExoProc("protocol", "run", "--wearer", "AB01", "--plan", "--seed", str(seed), "--store", str(tmp_path / "none.db"))
    assert again.wait(60) == 0 and again.text() == text  # --seed walks a stored run's order again
    assert not (tmp_path / "none.db").exists()  # nothing run, nothing stored

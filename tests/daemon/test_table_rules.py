"""The profile table can never make the daemon unable to start: one set of rules for every
change, refusals change nothing in memory or on disk, a bad file at start is survived."""

from __future__ import annotations

import json
import random
import shutil
import subprocess
import sys
import time
import unicodedata
from pathlib import Path

import pytest
import yaml
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from exo_daemon.control.profile_limits import ProfileLimits
from exo_daemon.control.profile_table import ProfileTable
from exo_daemon.control.table_file import (
    ProfileTables,
    TableRefused,
    file_text,
    last_good_path,
    load_tables,
    read_tables,
    save_table,
    table_from_rows,
    tables_from_text,
)
from exo_daemon.settings import load_exo_config
from exo_protocol import wire
from exo_protocol.profile import Profile, TableRow
from exo_protocol.zenoh_session import make_config
from tests.daemon.test_deployed_daemon import Motors, NotifySocket, config_folder, start_daemon
from tests.helpers import ExoProc, free_port, wait_for

ROOT = Path(__file__).resolve().parents[2]

CFG = load_exo_config()
GOOD = [15.0, 5.0, 37.0, 1.0, 65.0, -9.0]

BAD_ROWS = [
    ({"speed_mps": 5.0, "params": GOOD}, "speed_mps: expected a value <= 2.5"),
    ({"speed_mps": -1.0, "params": GOOD}, "speed_mps: expected a value >= 0.1"),
    ({"speed_mps": 0.0, "params": GOOD}, "speed_mps: expected a value >= 0.1"),
    ({"speed_mps": float("nan"), "params": GOOD}, "speed_mps: expected a finite number"),
    ({"speed_mps": "nan", "params": GOOD}, "speed_mps: expected a number"),
    ({"speed_mps": 1.0, "params": GOOD[:5]}, "params: expected a list of 6 items"),
    ({"speed_mps": 1.0, "params": [15, 5, 30, 1, 20, -9]}, "params.a3: knot times must be strictly increasing"),
    ({"speed_mps": 1.0, "params": [15, 12, 37, 1, 65, -9]}, "profile at 1 m/s refused: b1=12 Nm outside"),
    ({"speed_mps": 1.0, "params": [15, 5, 37, 1, 65, float("inf")]}, "expected a finite number"),
    ({"speed_mps": 1.0}, "params: required key is missing"),
    ({"speed_mps": 1.0, "params": GOOD, "extra": 1}, "extra: unknown key"),
]


@pytest.mark.parametrize(("row", "why"), BAD_ROWS)
def test_every_kind_of_bad_row_is_refused_saying_why(row, why):
    with pytest.raises(TableRefused, match=why.replace("[", r"\[")):
        table_from_rows([{"speed_mps": 0.6, "params": GOOD}, row], CFG.safe_bounds, CFG.actuator.peak_torque)


def test_repeated_speeds_and_torque_beyond_the_limiter_are_refused():
    with pytest.raises(TableRefused, match="distinct"):
        table_from_rows([{"speed_mps": 1.0, "params": GOOD}] * 2, CFG.safe_bounds)
    with pytest.raises(TableRefused, match="b3=-15 Nm beyond the daemon's torque limit 12 Nm"):
        table_from_rows([{"speed_mps": 1.0, "params": [15, 5, 37, 1, 65, -15]}], CFG.safe_bounds, 12.0)


def test_a_bad_file_at_start_falls_back_on_the_last_good_copy_then_on_no_table(tmp_path):
    path = tmp_path / "profiles.yaml"
    good = table_from_rows([{"speed_mps": 1.0, "params": GOOD}], CFG.safe_bounds)
    save_table(good, path)
    assert last_good_path(path).read_text() == path.read_text()
    path.write_text("profiles:\n  - {speed_mps: .nan, params: [15, 5, 37, 1, 65, -9]}\n")
    loaded = load_tables(path, CFG.safe_bounds)
    assert loaded.source == last_good_path(path) and loaded.tables.active().rows == good.rows
    assert "profiles.yaml did not load" in loaded.problem and "expected a finite number" in loaded.problem
    last_good_path(path).write_bytes(b"\x00\x01binary")
    loaded = load_tables(path, CFG.safe_bounds)
    assert loaded.source is None and len(loaded.tables.active()) == 0 and "no last good table" in loaded.problem


def _client(endpoint: str) -> zenoh.Session:
    return zenoh.open(make_config("client", [], [endpoint], False, 1000))


def _ask(z: zenoh.Session, key: str, payload: bytes) -> wire.Message:
    for r in z.get(key, payload=payload, timeout=5):
        assert r.ok is not None
        return wire.decode(r.ok.payload.to_bytes())
    raise AssertionError(f"no reply on {key}")


def test_a_refused_table_set_changes_nothing_in_memory_or_on_disk(daemon, endpoint, tmp_path):
    keys = wire.keys(daemon.cfg.device_id)
    table_path = daemon.node.table_path
    with _client(endpoint) as z:
        ok = _ask(z, keys.table, wire.encode(wire.TableSet(speed_mps=1.2, params=GOOD)))
        assert isinstance(ok, wire.Table) and [r.speed_mps for r in ok.rows] == [0.6, 1.0, 1.2, 1.4]
        before = (daemon.dm.profile.table.rows, table_path.read_bytes(), last_good_path(table_path).read_bytes())
        for row, _ in BAD_ROWS:
            for payload in (
                {"v": 2, "type": "table_set", **row},
                {"v": 2, "type": "table_set", "rows": [{"speed_mps": 0.6, "params": GOOD}, row]},
            ):
                raw = json.dumps(payload).replace("NaN", '"nan"').replace("Infinity", "1e999").encode()
                r = _ask(z, keys.table, raw)
                assert isinstance(r, wire.Reply) and not r.ok and r.error, (row, r)
        after = (daemon.dm.profile.table.rows, table_path.read_bytes(), last_good_path(table_path).read_bytes())
        assert after == before


def test_a_table_row_is_one_type_from_the_wire_through_the_daemon_and_its_file_and_back(daemon, endpoint):
    keys = wire.keys(daemon.cfg.device_id)
    rows = [TableRow(0.7, Profile(12, 4, 33, 1, 62, -7)), TableRow(1.3, Profile(18, 7.5, 39, 2, 70, -11))]
    with _client(endpoint) as z:
        back = _ask(z, keys.table, wire.encode(wire.TableSet(wearer="kim", rows=rows)))
        assert isinstance(back, wire.Table) and back.rows == rows
        held = daemon.node.commands.tables.table_for("kim").rows  # what the loop interpolates between
        from_file = read_tables(daemon.node.table_path, CFG.safe_bounds, CFG.actuator.peak_torque).table_for("kim").rows
        again = _ask(z, keys.table, wire.encode(wire.TableGet(wearer="kim")))
    assert isinstance(again, wire.Table)
    for stage in (back.rows, held, from_file, again.rows):
        assert list(stage) == rows and all(type(r) is TableRow and type(r.params) is Profile for r in stage), stage
    assert "params: [12.0, 4.0, 33.0, 1.0, 62.0, -7.0]" in daemon.node.table_path.read_text()  # the file's form: a list of six


def _random_message(rng: random.Random) -> tuple[str, bytes]:
    bounds = ((3, 25), (0, 10), (26, 48), (-3, 5), (50, 85), (-15, -4))
    good_row = {"speed_mps": round(rng.uniform(0.2, 2.4), 2), "params": [rng.uniform(lo, hi) for lo, hi in bounds]}
    bad_row = rng.choice(BAD_ROWS)[0]
    choices = [
        ("table", {"type": "table_set", **good_row}),
        ("table", {"type": "table_set", **bad_row}),
        ("table", {"type": "table_set", "rows": [good_row, bad_row]}),
        ("table", {"type": "table_set", "rows": [good_row] * rng.randint(0, 40)}),
        ("table", {"type": "table_get"}),
        (
            "apply",
            {
                "type": "apply",
                "mode": rng.choice(["trial", "table", "off", "fly"]),
                "params": good_row["params"] if rng.random() < 0.7 else [1, 2],
            },
        ),
        ("apply", {"type": "apply", "mode": "table", "label": "x" * rng.choice([3, 400])}),
        ("state", {"type": "state_request", "op": rng.choice(["assist", "off", "reset", "boom"])}),
        ("estop", {"type": "estop", "reason": "r" * rng.choice([5, 2000]), "source": "fuzz"}),
        ("state", {"type": "state_request", "op": "reset"}),
    ]
    key, body = rng.choice(choices)
    if body.get("mode") in ("table", "off"):
        body.pop("params", None)
    text = json.dumps({"v": 2, **body}).replace("NaN", '"nan"').replace("Infinity", "1e999")
    if rng.random() < 0.05:
        text = text[: rng.randint(0, len(text))]  # cut short
    return key, text.encode()


@pytest.mark.slow
@pytest.mark.xdist_group("shipped")  # the shipped exo venv
def test_the_deployed_daemon_restarts_from_its_own_files_after_any_sequence_of_messages(tmp_path):
    can_port, zenoh_port = free_port(), free_port()
    folder = config_folder(tmp_path, can_port, zenoh_port)
    endpoint = f"tcp/127.0.0.1:{zenoh_port}"
    motors = Motors(folder, can_port)
    notify = NotifySocket(tmp_path / "notify.sock")
    rng = random.Random(7)
    try:
        for round_no in range(2):
            daemon = start_daemon(folder, notify)
            try:
                wait_for(lambda n=round_no: len(notify.times("READY=1")) > n, 30, f"READY=1 (start {round_no + 1})")
                keys = wire.keys("exo1")
                with _client(endpoint) as z:
                    status: list[wire.Status] = []

                    def on_status(sample: zenoh.Sample, into: list[wire.Status] = status) -> None:
                        into.append(wire.decode_as(sample.payload.to_bytes(), wire.Status))

                    sub = z.declare_subscriber(keys.status, on_status)
                    for _ in range(300):
                        key, payload = _random_message(rng)
                        reply = _ask(z, getattr(keys, key), payload)  # an answer must come
                        assert isinstance(reply, (wire.Reply, wire.Table)), reply
                    time.sleep(0.5)
                    assert status, "no status"
                    assert not status[-1].warnings, status[-1].warnings  # every start loaded its own profiles.yaml
                    sub.undeclare()
                daemon.terminate()
                out, err = daemon.communicate(timeout=20)
                assert daemon.returncode == 0, err
                assert "Traceback" not in err
            finally:
                if daemon.poll() is None:
                    daemon.kill()
        table = yaml.safe_load((folder / "profiles.yaml").read_text())
        assert table_from_rows(table["profiles"], load_exo_config(folder / "exo.yaml").safe_bounds) is not None
    finally:
        notify.close()
        motors.close()


@pytest.mark.slow
@pytest.mark.xdist_group("shipped")  # the shipped exo venv
def test_a_bad_profiles_file_at_start_starts_off_and_says_why(tmp_path):
    can_port, zenoh_port = free_port(), free_port()
    folder = config_folder(tmp_path, can_port, zenoh_port)
    save_table(table_from_rows([{"speed_mps": 1.0, "params": GOOD}], CFG.safe_bounds), folder / "profiles.yaml")
    (folder / "profiles.yaml").write_text("profiles: [{speed_mps: 1.0, params: [1, 2]}]\n")
    motors = Motors(folder, can_port)
    notify = NotifySocket(tmp_path / "notify.sock")
    daemon = start_daemon(folder, notify)
    try:
        wait_for(lambda: notify.times("READY=1"), 30, "READY=1 despite the bad profiles.yaml")
        with _client(f"tcp/127.0.0.1:{zenoh_port}") as z:
            status: list[wire.Status] = []
            tables: list[wire.Table] = []
            sub = z.declare_subscriber(wire.keys("exo1").status, lambda s: status.append(wire.decode_as(s.payload.to_bytes(), wire.Status)))
            sub2 = z.declare_subscriber(
                wire.keys("exo1").table_state, lambda s: tables.append(wire.decode_as(s.payload.to_bytes(), wire.Table))
            )
            wait_for(lambda: status and tables, 10, "a status and the table")
            st = status[-1]
            assert st.mode == "off" and any("profiles.yaml did not load" in w and "last good" in w for w in st.warnings), st
            assert [r.speed_mps for r in tables[-1].rows] == [1.0]
            sub.undeclare()
            sub2.undeclare()
        res = subprocess.run(
            [str(Path(sys.executable).with_name("exo")), "check-config", "--config", str(folder)], capture_output=True, text=True
        )
        assert res.returncode == 2 and "profiles.yaml did not load" in res.stderr and "profiles.last-good.yaml" in res.stderr
        daemon.terminate()
        _, err = daemon.communicate(timeout=20)
        assert daemon.returncode == 0 and "profiles.yaml did not load" in err
    finally:
        if daemon.poll() is None:
            daemon.kill()
        notify.close()
        motors.close()


NAME_CHARS = st.sampled_from("aAeEkKmMzZßſıİσςΣ \u0301\u0308\u030a\u00e9\u00c9\u212b\u00c5\ufb01Ωω\u2126ǅǄǆ:#'\"-&*!|>{}[],")
NAME_CHARS |= st.characters()
YAML_WORDS = st.sampled_from(
    ["null", "Null", "~", "123", "0x1F", "1e3", ".inf", "yes", "No", "on", "true", "- a", "a: b", "#x", "&a", "*a", "!x", "'", '"']
)
NAMES = (st.text(NAME_CHARS, min_size=1, max_size=64) | YAML_WORDS).filter(lambda n: wire.wearer_problem(n) is None)


@settings(max_examples=150, deadline=None)
@given(a=NAMES, b=NAMES)
def test_wearer_names_are_one_wearer_whatever_their_form_and_always_read_back_from_the_file(a, b):
    limits = ProfileLimits(CFG.safe_bounds, CFG.actuator.peak_torque)
    one = ProfileTable([TableRow(1.0, Profile(*GOOD))], limits)
    two = ProfileTable([TableRow(0.8, Profile(*GOOD))], limits)
    tables = ProfileTables(one, {}).with_table(a, one)
    for variant in (unicodedata.normalize("NFD", a), a.upper(), a.lower(), a.casefold()):
        if wire.wearer_problem(variant) is None:  # (upper-casing can lengthen a name past 64 characters)
            assert tables.stored_name(variant) == wire.wearer_name(a)
            assert tables.with_table(variant, two).wearers.keys() == tables.wearers.keys()
    both = tables.with_table(b, two).with_selected(b)
    same = wire.wearer_key(a) == wire.wearer_key(b)
    assert len(both.wearers) == (1 if same else 2)
    assert both.selected == (wire.wearer_name(a) if same else wire.wearer_name(b))
    text = file_text(both, Path("profiles.yaml"))
    back = tables_from_text(text, "profiles.yaml", limits)  # as the next start reads it
    assert back.selected == both.selected and {n: t.rows for n, t in back.wearers.items()} == {n: t.rows for n, t in both.wearers.items()}
    assert back.table_for(b).rows == two.rows and back.active().rows == two.rows


def _daemon_folder(tmp_path: Path, zenoh_port: int) -> Path:
    """A copy of the shipped config with the daemon on the simulated exo, its Zenoh on ``zenoh_port``."""
    folder = tmp_path / "config"
    shutil.copytree(ROOT / "config", folder)
    exo = yaml.safe_load((folder / "exo.yaml").read_text())
    exo["network"] |= {"listen": [f"tcp/127.0.0.1:{zenoh_port}"], "lease_ms": 1000}
    (folder / "exo.yaml").write_text(yaml.safe_dump(exo, sort_keys=False))
    return folder


def _start(folder: Path, *args: str) -> ExoProc:
    proc = ExoProc("daemon", "run", "--config", str(folder), *args)
    wait_for(lambda: any(line.startswith("exo daemon:") for line in proc.lines) or proc.p.poll() is not None, 60, "the daemon's start")
    assert proc.p.poll() is None, proc.text()
    return proc


CLINIC_NOTES = "# Clinic notes, kept by the daemon: Kim prefers a gentle push-off (2026-12-01).\n# Zoé: see her file.\n"


@pytest.mark.slow
def test_a_change_profiles_yaml_could_not_be_read_back_from_is_refused_and_the_next_start_keeps_every_table(tmp_path):
    zenoh_port = free_port()
    folder = _daemon_folder(tmp_path, zenoh_port)
    path = folder / "profiles.yaml"
    one = [{"speed_mps": 1.0, "params": GOOD}]
    full_rows = [{"speed_mps": round(0.2 + 0.07 * i, 2), "params": GOOD} for i in range(wire.MAX_TABLE_ROWS)]
    wearers = {"Kim": full_rows, "Zoé": one} | {f"w{i:03d}": one for i in range(wire.MAX_WEARERS - 2)}
    shipped = (ROOT / "config" / "profiles.yaml").read_text()
    default = shipped[shipped.index("profiles:") :].replace("-11.0]", "-11.0]  # fast walkers: checked 2026-12-01")
    people = yaml.safe_dump({"wearers": wearers}, allow_unicode=True).replace("  Zoé:", "  # Zoé: afternoon group\n  Zoé:")
    path.write_text(CLINIC_NOTES + default + people)  # a clinician's comments, on top and further down
    path.chmod(0o640)
    daemon = _start(folder)
    keys = wire.keys("exo1")
    try:
        with _client(f"tcp/127.0.0.1:{zenoh_port}") as z:

            def refused(key: str, body: dict) -> wire.Message:
                r = _ask(z, key, json.dumps({"v": 2} | body).encode())
                assert isinstance(r, (wire.Reply, wire.Table)) and not r.ok, (body, r)
                return r

            # the file is full: a new wearer, selected or given a row, is refused, saying why
            for i in range(270):
                r = refused(keys.wearer, {"type": "wearer_select", "wearer": f"new-{i}"})
                assert r.code == wire.Code.FULL and "at most 256 wearers" in r.error, r
            r = refused(keys.table, {"type": "table_set", "wearer": "brand new", "speed_mps": 1.0, "params": GOOD})
            assert r.code == wire.Code.FULL
            r = refused(keys.table, {"type": "table_set", "wearer": "KIM", "speed_mps": 2.45, "params": GOOD})  # a 33rd speed
            assert r.code == wire.Code.FULL and "at most 32 speeds" in r.error, r
            for wearer in ("", "Kim"):
                r = refused(keys.table, {"type": "table_set", "wearer": wearer, "rows": []})
                assert r.code == wire.Code.BAD_REQUEST and "at least one row" in r.error
            assert path.read_text().startswith(CLINIC_NOTES) and "new-" not in path.read_text()
            # "kim", "KIM" and "Kim" are one wearer; "Zoé" typed with a combining accent is "Zoé"
            back = _ask(z, keys.table, wire.encode(wire.TableSet(wearer="kim", speed_mps=0.2, params=Profile(16, 4, 37, 1, 65, -9))))
            assert isinstance(back, wire.Table) and back.ok and back.wearer == "Kim" and len(back.rows) == 32, back
            assert "kim" not in back.wearers and len(back.wearers) == wire.MAX_WEARERS
            zoe = _ask(z, keys.table, wire.encode(wire.TableGet(wearer="ZOE\u0301")))
            assert isinstance(zoe, wire.Table) and zoe.wearer == "Zoé" and [r.speed_mps for r in zoe.rows] == [1.0], zoe
            sel = _ask(z, keys.wearer, wire.encode(wire.WearerSelect(wearer="kIM")))
            assert isinstance(sel, wire.Reply) and sel.ok and sel.detail["wearer"] == "Kim", sel
            # the default table keeps a row
            for speed in (0.6, 1.0):
                assert _ask(z, keys.table, wire.encode(wire.TableSet(delete_speed_mps=speed))).ok
            r = refused(keys.table, {"type": "table_set", "delete_speed_mps": 1.4})
            assert "keeps at least one row" in r.error
        assert daemon.stop() == 0, daemon.text()
        text = path.read_text()
        assert text.startswith(CLINIC_NOTES) and (path.stat().st_mode & 0o777) == 0o640
        assert "  # Zoé: afternoon group\n  Zoé:" in text and "-11.0]  # fast walkers: checked 2026-12-01\n" in text, text[:3000]
        assert last_good_path(path).read_text() == text
        # the next start reads it all back: no warning, every wearer, the one selected
        daemon = _start(folder)
        with _client(f"tcp/127.0.0.1:{zenoh_port}") as z:
            status: list[wire.Status] = []
            sub = z.declare_subscriber(keys.status, lambda s: status.append(wire.decode_as(s.payload.to_bytes(), wire.Status)))
            wait_for(lambda: status, 20, "a status")
            sub.undeclare()
            assert status[-1].warnings == [] and status[-1].wearer == "Kim", status[-1]
            got = _ask(z, keys.table, wire.encode(wire.TableGet()))
            assert isinstance(got, wire.Table) and got.wearer == "Kim" and got.rows[0].params == Profile(16, 4, 37, 1, 65, -9)
            assert len(got.wearers) == wire.MAX_WEARERS
        assert daemon.stop() == 0
        assert "no last good" not in daemon.text() and "Traceback" not in daemon.text(), daemon.text()
    finally:
        daemon.stop()

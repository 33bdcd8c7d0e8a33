"""A damaged session store is refused on open, with the way out, and never written to; backups restore it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from exo_pbbo.session.runner import SessionRunner
from exo_pbbo.session.store import SessionStore, StoreCorrupt, backups
from tests.helpers import small_config

EXO = str(Path(sys.executable).with_name("exo"))


def session_cmd(store: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([EXO, "session", "--store", str(store), *args], capture_output=True, text=True, timeout=60)


def make_store(path: Path) -> None:
    with SessionStore(path) as store:
        runner = SessionRunner.create(store, "kim", 1.0, small_config(3, 1), seed=1)
        for i in range(4):
            cur = runner.current()
            runner.record(f"v{i}", cur.idx, "A")
        for i in range(40):  # more pages, so a damaged page is not the header's
            store.wearer_id(f"wearer-{i}-" + "x" * 80)


def truncate(p: Path) -> None:
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2 + 100])


def garbage_header(p: Path) -> None:
    data = bytearray(p.read_bytes())
    data[:16] = b"definitely not!!"
    p.write_bytes(bytes(data))


def bad_page(p: Path) -> None:
    data = bytearray(p.read_bytes())
    page = 4096
    data[2 * page + 100 : 2 * page + 600] = b"\xff" * 500
    p.write_bytes(bytes(data))


def as_folder(p: Path) -> None:
    p.unlink()
    p.mkdir()


@pytest.mark.slow
@pytest.mark.parametrize("damage", [truncate, garbage_header, bad_page, as_folder], ids=lambda f: f.__name__)
def test_every_kind_of_damage_is_refused_with_the_way_out_and_nothing_written(tmp_path, damage):
    db = tmp_path / "sessions.db"
    make_store(db)
    with SessionStore(db) as store:  # checkpoint the WAL into the file
        store._db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    damage(db)
    before = db.read_bytes() if db.is_file() else None
    with pytest.raises(StoreCorrupt, match="cannot be trusted") as err:
        SessionStore(db)
    assert "Nothing was written to it" in str(err.value)
    for args in (
        ["list"],
        ["show", "1"],
        ["export", "1"],
        ["report"],
        ["run", "--add-wearer", "--wearer", "kim", "--connect", "tcp/127.0.0.1:9"],
        ["check"],
    ):
        res = session_cmd(db, *args)
        assert res.returncode == 2, (args, res.returncode, res.stderr)
        assert "cannot be trusted" in res.stderr and "Traceback" not in res.stderr, (args, res.stderr)
    if before is not None:
        assert db.read_bytes() == before  # not one byte written into it


@pytest.mark.slow
def test_a_finished_session_leaves_a_backup_that_restores_the_store(tmp_path):
    db = tmp_path / "sessions.db"
    with SessionStore(db) as store:
        runner = SessionRunner.create(store, "kim", 1.0, small_config(2, 1), seed=1)
        while (cur := runner.current()) is not None:
            runner.record(f"v{cur.idx}", cur.idx, "A")
    found = backups(db)
    assert len(found) == 1
    garbage_header(db)
    res = session_cmd(db, "list")
    assert res.returncode == 2 and f"exo session restore {found[0]}" in res.stderr
    res = subprocess.run([EXO, "session", "--store", str(db), "restore", str(found[0])], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert list(tmp_path.glob("sessions.db.damaged-*"))  # the damaged store is kept
    listed = session_cmd(db, "list")
    assert listed.returncode == 0 and "done" in listed.stdout
    assert "OK, 1 sessions, 3 votes" in session_cmd(db, "check").stdout

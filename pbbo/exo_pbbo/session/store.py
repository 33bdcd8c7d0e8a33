"""SQLite store of wearers, sessions and votes. Every vote is committed on its own.

A vote row is written (and committed, WAL journal, ``synchronous=FULL``) before the
model sees it, so a crash at any moment loses no vote; ``vote_id`` is the primary key,
so a vote sent twice is stored once.

A store is checked before anything is written to it (:func:`check_store`: a file, an
SQLite database, ``PRAGMA quick_check`` clean, the tables this code expects); one that
fails is refused with :class:`StoreCorrupt`, which names the problem and the way out,
and is never written to. A write the disk refuses (full, an I/O error, read-only) raises
:class:`StoreUnwritable`, naming the store and the reason: SQLite rolls that write back, so
everything committed before stays stored and the store stays whole. Each finished session leaves a backup copy beside the store
(``<store>.backup-<time>``, the newest few kept), which ``exo session restore`` puts back.
"""

from __future__ import annotations

import json
import logging
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from exo_protocol import wire
from exo_protocol.seeds import check_seed

log = logging.getLogger("exo.session")

SCHEMA = """
CREATE TABLE IF NOT EXISTS wearers (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    created REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS sessions (
    id INTEGER PRIMARY KEY,
    wearer_id INTEGER NOT NULL REFERENCES wearers(id),
    speed_mps REAL NOT NULL,
    seed INTEGER NOT NULL,
    settings TEXT NOT NULL,
    status TEXT NOT NULL DEFAULT 'running',
    created REAL NOT NULL,
    finished REAL,
    va REAL,
    best TEXT
);
CREATE TABLE IF NOT EXISTS votes (
    vote_id TEXT PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    idx INTEGER NOT NULL,
    kind TEXT NOT NULL CHECK (kind IN ('opt', 'val')),
    x_a TEXT NOT NULL,
    x_b TEXT NOT NULL,
    pref INTEGER NOT NULL CHECK (pref IN (-1, 0, 1)),
    optimized_is_a INTEGER,
    created REAL NOT NULL,
    UNIQUE (session_id, idx)
);
CREATE TABLE IF NOT EXISTS conditions (
    id INTEGER PRIMARY KEY,
    wearer_id INTEGER NOT NULL REFERENCES wearers(id),
    name TEXT NOT NULL,
    mode TEXT NOT NULL,
    speed_mps REAL,
    planned_s REAL NOT NULL,
    started REAL NOT NULL,
    ended REAL,
    outcome TEXT NOT NULL DEFAULT 'running'
);
CREATE TABLE IF NOT EXISTS protocol_runs (
    id INTEGER PRIMARY KEY,
    wearer_id INTEGER NOT NULL REFERENCES wearers(id),
    condition_order TEXT NOT NULL,
    speed_order TEXT NOT NULL,
    seed INTEGER,
    plan TEXT NOT NULL,
    started REAL NOT NULL,
    ended REAL,
    outcome TEXT NOT NULL DEFAULT 'running'
);
"""

#: Columns added to a store made by an earlier version of this schema: (table, column, declaration).
MIGRATIONS = (
    ("wearers", "mass_kg", "REAL"),
    ("wearers", "height_m", "REAL"),
    ("wearers", "age_years", "INTEGER"),
    ("wearers", "sex", "TEXT"),
    ("wearers", "notes", "TEXT NOT NULL DEFAULT ''"),
    ("sessions", "accepted", "INTEGER NOT NULL DEFAULT 0"),
    ("wearers", "walked_s", "REAL NOT NULL DEFAULT 0"),
    ("wearers", "last_walk", "REAL"),
    ("conditions", "run_id", "INTEGER"),
)
WEARER_FIELDS = ("mass_kg", "height_m", "age_years", "sex", "notes")


@dataclass(frozen=True)
class Wearer:
    """A wearer's record: who is assisted (the daemon keeps one profile table per wearer, by name)."""

    id: int
    name: str
    mass_kg: float | None  # kg, for the metabolic analysis
    height_m: float | None  # m
    age_years: int | None
    sex: str | None
    notes: str
    created: float


@dataclass(frozen=True)
class VoteRow:
    vote_id: str
    session_id: int
    idx: int
    kind: str
    x_a: list[float]
    x_b: list[float]
    pref: int
    optimized_is_a: bool | None
    created: float


SQLITE_HEADER = b"SQLite format 3\x00"
EXPECTED = {
    "wearers": {"id", "name", "created"},
    "sessions": {"id", "wearer_id", "speed_mps", "seed", "settings", "status", "created", "finished", "va", "best"},
    "votes": {"vote_id", "session_id", "idx", "kind", "x_a", "x_b", "pref", "optimized_is_a", "created"},
}
BACKUPS_KEPT = 5


class StoreCorrupt(RuntimeError):
    """The store cannot be trusted; ``str()`` says why and how to get back to work."""


class StoreUnwritable(RuntimeError):
    """A write to the store failed (a full disk, an I/O error, a read-only file): that write
    is not stored, everything committed before is; ``str()`` says which store and why."""


#: SQLite's primary result codes for a store that cannot take a write now.
_UNWRITABLE = {8: "the store is read-only", 10: "a disk I/O error", 13: "the disk is full", 14: "its file cannot be opened"}


class _Connection(sqlite3.Connection):
    """An SQLite connection whose failed writes say what happened (:class:`StoreUnwritable`)."""

    store_path = ""

    def execute(self, sql: str, parameters: Any = (), /) -> sqlite3.Cursor:
        try:
            return super().execute(sql, parameters)
        except sqlite3.OperationalError as err:
            raise self._unwritable(err) from None

    def executescript(self, sql_script: str, /) -> sqlite3.Cursor:
        try:
            return super().executescript(sql_script)
        except sqlite3.OperationalError as err:
            raise self._unwritable(err) from None

    def _unwritable(self, err: sqlite3.OperationalError) -> Exception:
        code = getattr(err, "sqlite_errorcode", 0) & 0xFF
        if code not in _UNWRITABLE:
            return err
        return StoreUnwritable(
            f"session store {self.store_path} cannot be written ({_UNWRITABLE[code]}: {err}): this change was not stored;"
            " everything stored before is intact. Free space (or fix the disk) and run the command again"
        )


def backups(path: Path) -> list[Path]:
    """The store's backup copies, newest first."""
    return sorted(path.parent.glob(f"{path.name}.backup-*"), reverse=True)


def check_store(path: Path) -> str | None:
    """Why the store at ``path`` cannot be trusted, or None (a missing or empty file is a new store)."""
    if path.is_dir():
        return "it is a folder, not a file"
    if not path.exists() or path.stat().st_size == 0:
        return None
    try:
        with path.open("rb") as f:
            head = f.read(len(SQLITE_HEADER))
    except OSError as err:
        return f"it cannot be read ({err.strerror or err})"
    if head != SQLITE_HEADER:
        return "it is not an SQLite database (its header is wrong)"
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            result = db.execute("PRAGMA quick_check").fetchall()
            if result != [("ok",)]:
                return f"SQLite's integrity check failed: {'; '.join(str(r[0]) for r in result[:3])}"
            tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            for table, columns in EXPECTED.items():
                if table not in tables:
                    if tables:
                        return f"it has no {table} table: another program's database?"
                    continue
                have = {r[1] for r in db.execute(f"PRAGMA table_info({table})")}
                if not columns <= have:
                    return f"its {table} table lacks {', '.join(sorted(columns - have))}"
        finally:
            db.close()
    except sqlite3.DatabaseError as err:
        return f"SQLite cannot read it: {err}"
    return None


def _refusal(path: Path, why: str) -> StoreCorrupt:
    found = backups(path)
    way_out = (
        f"restore the newest backup with `exo session restore {found[0]}` (it keeps the damaged store beside it)"
        if found
        else f"there is no backup beside it: move it aside (e.g. `mv {path} {path}.damaged`) to start a new store"
    )
    return StoreCorrupt(f"session store {path} cannot be trusted: {why}. Nothing was written to it; {way_out}")


class SessionStore:
    """Thread-safe (one connection, one lock); usable as a context manager.

    :class:`StoreCorrupt` if the file at ``path`` fails :func:`check_store`.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        why = check_store(self.path)
        if why is not None:
            raise _refusal(self.path, why)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None, factory=_Connection)
        self._db.store_path = str(self.path)
        try:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.execute("PRAGMA foreign_keys=ON")
            self._db.executescript(SCHEMA)
            for table, column, decl in MIGRATIONS:
                have = {r[1] for r in self._db.execute(f"PRAGMA table_info({table})")}
                if column not in have:
                    self._db.execute(f"ALTER TABLE {table} ADD COLUMN {column} {decl}")
        except BaseException:
            self._db.close()
            raise
        self._lock = threading.Lock()

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> SessionStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _one(self, sql: str, args: tuple = ()) -> Any:
        with self._lock:
            return self._db.execute(sql, args).fetchone()

    def _all(self, sql: str, args: tuple = ()) -> list:
        with self._lock:
            return self._db.execute(sql, args).fetchall()

    # --- wearers and sessions -----------------------------------------------------------
    def known_as(self, name: str) -> str:
        """The name the wearer ``name`` is stored under: names are one wearer whatever their
        Unicode form or case (:func:`exo_protocol.wire.wearer_key`); ``name`` in NFC if new."""
        key = wire.wearer_key(name)
        for (stored,) in self._all("SELECT name FROM wearers"):
            if wire.wearer_key(stored) == key:
                return str(stored)
        return wire.wearer_name(name)

    def wearer_id(self, name: str) -> int:
        """Id of the wearer ``name`` (in any Unicode form or case), created if new."""
        if not name or len(name) > 100:
            raise ValueError("a wearer needs a name of 1 to 100 characters")
        name = self.known_as(name)
        with self._lock:
            self._db.execute("INSERT OR IGNORE INTO wearers(name, created) VALUES (?, ?)", (name, time.time()))
            return self._db.execute("SELECT id FROM wearers WHERE name = ?", (name,)).fetchone()[0]

    def add_wearer(self, name: str, **fields: object) -> Wearer:
        """A new wearer's record; ``ValueError`` if the name is taken or a field is not one of :data:`WEARER_FIELDS`."""
        unknown = sorted(set(fields) - set(WEARER_FIELDS))
        if unknown:
            raise ValueError(f"unknown wearer field {unknown[0]!r} (known: {', '.join(WEARER_FIELDS)})")
        if not name or len(name) > 64:
            raise ValueError("a wearer needs a name of 1 to 64 characters")
        existing = self.known_as(name)
        name = wire.wearer_name(name)
        with self._lock:
            if self._db.execute("SELECT 1 FROM wearers WHERE name = ?", (existing,)).fetchone():
                same = "" if existing == name else " (names are compared ignoring case and Unicode form)"
                raise ValueError(f"a wearer named {existing!r} exists already{same} (`exo wearer show {existing}`)")
            cols = ["name", "created", *fields]
            self._db.execute(
                f"INSERT INTO wearers({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})", (name, time.time(), *fields.values())
            )
        return self.wearer(name)

    def update_wearer(self, name: str, **fields: object) -> Wearer:
        unknown = sorted(set(fields) - set(WEARER_FIELDS))
        if unknown:
            raise ValueError(f"unknown wearer field {unknown[0]!r} (known: {', '.join(WEARER_FIELDS)})")
        w = self.wearer(name)
        wid, name = w.id, w.name
        if fields:
            with self._lock:
                self._db.execute(f"UPDATE wearers SET {', '.join(f'{k} = ?' for k in fields)} WHERE id = ?", (*fields.values(), wid))
        return self.wearer(name)

    def wearer(self, name: str) -> Wearer:
        """The wearer's record; ``KeyError`` if there is none."""
        row = self._one(f"SELECT id, name, {', '.join(WEARER_FIELDS)}, created FROM wearers WHERE name = ?", (self.known_as(name),))
        if row is None:
            raise KeyError(f"no wearer {name!r} (`exo wearer add {name}` makes one; `exo wearer list` shows them)")
        return Wearer(*row)

    def walking(self, name: str) -> tuple[float, float | None]:
        """(s walked since the wearer's last rest, Unix time it was saved or None)."""
        row = self._one("SELECT walked_s, last_walk FROM wearers WHERE name = ?", (name,))
        if row is None:
            raise KeyError(f"no wearer {name!r}")
        return float(row[0]), row[1]

    def save_walking(self, name: str, walked_s: float, at: float) -> None:
        """The wearer has walked ``walked_s`` s since their last rest, as of ``at`` (Unix time)."""
        with self._lock:
            self._db.execute("UPDATE wearers SET walked_s = ?, last_walk = ? WHERE name = ?", (float(walked_s), float(at), name))

    def wearers(self) -> list[Wearer]:
        return [Wearer(*r) for r in self._all(f"SELECT id, name, {', '.join(WEARER_FIELDS)}, created FROM wearers ORDER BY name")]

    # --- results per wearer and speed ------------------------------------------------------
    def accept(self, session_id: int) -> dict:
        """Make a finished session the wearer's accepted result at its speed (the one before is
        kept, no longer accepted); returns the session."""
        info = self.session(session_id)
        if info["status"] != "done" or info["best"] is None:
            raise ValueError(f"session {session_id} is not finished: only a finished session's profile can be accepted")
        with self._lock:
            wid = self._db.execute("SELECT wearer_id FROM sessions WHERE id = ?", (session_id,)).fetchone()[0]
            self._db.execute("BEGIN IMMEDIATE")
            try:
                self._db.execute("UPDATE sessions SET accepted = 0 WHERE wearer_id = ? AND speed_mps = ?", (wid, info["speed_mps"]))
                self._db.execute("UPDATE sessions SET accepted = 1 WHERE id = ?", (session_id,))
                self._db.execute("COMMIT")
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
        return self.session(session_id)

    def accepted(self, wearer: str, speed_mps: float) -> int | None:
        """The session accepted for ``wearer`` at ``speed_mps``, or None."""
        row = self._one(
            "SELECT s.id FROM sessions s JOIN wearers w ON w.id = s.wearer_id WHERE w.name = ? AND s.speed_mps = ? AND s.accepted = 1",
            (self.known_as(wearer), float(speed_mps)),
        )
        return None if row is None else int(row[0])

    def row_in_words(self, wearer: str, speed_mps: float) -> str:
        """What ``wearer``'s table holds at ``speed_mps``, in words: "session 3's row at 1 m/s
        (VA 1.00)", or "no session's row at 1 m/s" when no session is accepted there."""
        before = self.accepted(wearer, speed_mps)
        if before is None:
            return f"no session's row at {speed_mps:g} m/s"
        va = self.session(before)["va"]
        return f"session {before}'s row at {speed_mps:g} m/s" + (f" (VA {va:.2f})" if va is not None else "")

    # --- conditions of a study protocol ---------------------------------------------------
    def start_protocol_run(self, wearer: str, condition_order: str, speed_order: str, seed: int | None, plan: list[dict]) -> int:
        """Store a protocol day about to be walked: its orders, the seed that drew them and the plan (JSON); returns its id."""
        wid = self.wearer_id(wearer)
        with self._lock:
            cur = self._db.execute(
                "INSERT INTO protocol_runs(wearer_id, condition_order, speed_order, seed, plan, started) VALUES (?, ?, ?, ?, ?, ?)",
                (wid, condition_order, speed_order, seed, json.dumps(plan), time.time()),
            )
            assert cur.lastrowid is not None
            return int(cur.lastrowid)

    def end_protocol_run(self, run_id: int, outcome: str = "done") -> None:
        with self._lock:
            self._db.execute("UPDATE protocol_runs SET ended = ?, outcome = ? WHERE id = ?", (time.time(), outcome, run_id))

    def protocol_runs(self, wearer: str) -> list[dict]:
        """``wearer``'s protocol days, oldest first, each with its plan as a list."""
        rows = self._all(
            "SELECT r.id, r.condition_order, r.speed_order, r.seed, r.plan, r.started, r.ended, r.outcome FROM protocol_runs r "
            "JOIN wearers w ON w.id = r.wearer_id WHERE w.name = ? ORDER BY r.id",
            (self.known_as(wearer),),
        )
        keys = ("id", "condition_order", "speed_order", "seed", "plan", "started", "ended", "outcome")
        return [dict(zip(keys, r, strict=True)) | {"plan": json.loads(r[4])} for r in rows]

    def start_condition(self, wearer: str, name: str, mode: str, speed_mps: float | None, planned_s: float,
                        run_id: int | None = None) -> int:  # fmt: skip
        wid = self.wearer_id(wearer)
        with self._lock:
            cur = self._db.execute(
                "INSERT INTO conditions(wearer_id, name, mode, speed_mps, planned_s, started, run_id) VALUES (?, ?, ?, ?, ?, ?, ?)",
                (wid, name, mode, speed_mps, planned_s, time.time(), run_id),
            )
            assert cur.lastrowid is not None
            return int(cur.lastrowid)

    def end_condition(self, condition_id: int, outcome: str = "done") -> None:
        with self._lock:
            self._db.execute("UPDATE conditions SET ended = ?, outcome = ? WHERE id = ?", (time.time(), outcome, condition_id))

    def close_running_conditions(self, wearer: str, outcome: str) -> list[dict]:
        """Close ``wearer``'s conditions still marked running (their run ended without closing
        them) with ``outcome``, ended now; returns them as they were."""
        left = [c for c in self.conditions(wearer) if c["outcome"] == "running"]
        for c in left:
            self.end_condition(c["id"], outcome)
        return left

    def conditions(self, wearer: str) -> list[dict]:
        rows = self._all(
            "SELECT c.id, c.name, c.mode, c.speed_mps, c.planned_s, c.started, c.ended, c.outcome, c.run_id FROM conditions c "
            "JOIN wearers w ON w.id = c.wearer_id WHERE w.name = ? ORDER BY c.id",
            (self.known_as(wearer),),
        )
        keys = ("id", "name", "mode", "speed_mps", "planned_s", "started", "ended", "outcome", "run_id")
        return [dict(zip(keys, r)) for r in rows]

    def create_session(self, wearer: str, speed_mps: float, seed: int, settings: dict) -> int:
        seed = check_seed(seed)
        wid = self.wearer_id(wearer)
        with self._lock:
            cur = self._db.execute(
                "INSERT INTO sessions(wearer_id, speed_mps, seed, settings, created) VALUES (?, ?, ?, ?, ?)",
                (wid, float(speed_mps), int(seed), json.dumps(settings), time.time()),
            )
            assert cur.lastrowid is not None
            return int(cur.lastrowid)

    def session(self, session_id: int) -> dict:
        row = self._one(
            "SELECT s.id, w.name, s.speed_mps, s.seed, s.settings, s.status, s.created, s.finished, s.va, s.best, s.accepted "
            "FROM sessions s JOIN wearers w ON w.id = s.wearer_id WHERE s.id = ?",
            (session_id,),
        )
        if row is None:
            raise KeyError(f"no session {session_id}")
        keys = ("id", "wearer", "speed_mps", "seed", "settings", "status", "created", "finished", "va", "best", "accepted")
        out = dict(zip(keys, row))
        out["settings"] = json.loads(out["settings"])
        out["best"] = json.loads(out["best"]) if out["best"] else None
        out["accepted"] = bool(out["accepted"])
        return out

    def sessions(self, wearer: str | None = None) -> list[dict]:
        sql = "SELECT s.id FROM sessions s JOIN wearers w ON w.id = s.wearer_id"
        rows = self._all(sql + (" WHERE w.name = ?" if wearer else "") + " ORDER BY s.id", (self.known_as(wearer),) if wearer else ())
        return [self.session(r[0]) | {"votes": self.count_votes(r[0])} for r in rows]

    def latest_running(self, wearer: str, speed_mps: float) -> int | None:
        row = self._one(
            "SELECT s.id FROM sessions s JOIN wearers w ON w.id = s.wearer_id "
            "WHERE w.name = ? AND s.speed_mps = ? AND s.status = 'running' ORDER BY s.id DESC LIMIT 1",
            (self.known_as(wearer), float(speed_mps)),
        )
        return None if row is None else int(row[0])

    def finish(self, session_id: int, va: float | None, best: list[float]) -> None:
        """Mark a session done with its VA (None without validation pairs) and recommendation,
        then leave a backup copy of the store beside it."""
        with self._lock:
            self._db.execute(
                "UPDATE sessions SET status = 'done', finished = ?, va = ?, best = ? WHERE id = ?",
                (time.time(), None if va is None else float(va), json.dumps([float(v) for v in best]), session_id),
            )
        try:
            self.backup()
        except StoreUnwritable as err:  # the session is stored: only its spare copy is missing
            log.warning("%s", err)

    def backup(self) -> Path:
        """A consistent copy of the store beside it (SQLite's online backup); the newest few are kept."""
        dest = self.path.with_name(f"{self.path.name}.backup-{time.strftime('%Y%m%d-%H%M%S')}-{time.time_ns() % 1_000_000:06d}")
        with self._lock:
            try:
                target = sqlite3.connect(dest)
                try:
                    self._db.backup(target)
                finally:
                    target.close()
            except sqlite3.OperationalError as err:
                dest.unlink(missing_ok=True)
                raise StoreUnwritable(f"no backup copy of session store {self.path} was made ({err}): the store itself is intact") from None
        for old in backups(self.path)[BACKUPS_KEPT:]:
            old.unlink(missing_ok=True)
        return dest

    # --- votes ---------------------------------------------------------------------------
    def add_vote(self, row: VoteRow) -> bool:
        """Store one vote; False (nothing written) if its ``vote_id`` is already stored."""
        with self._lock:
            try:
                self._db.execute(
                    "INSERT INTO votes(vote_id, session_id, idx, kind, x_a, x_b, pref, optimized_is_a, created) VALUES (?,?,?,?,?,?,?,?,?)",
                    (
                        row.vote_id,
                        row.session_id,
                        row.idx,
                        row.kind,
                        json.dumps(row.x_a),
                        json.dumps(row.x_b),
                        row.pref,
                        None if row.optimized_is_a is None else int(row.optimized_is_a),
                        row.created,
                    ),
                )
            except sqlite3.IntegrityError as err:
                if "votes.vote_id" in str(err):
                    return False
                why = f"vote refused: comparison {row.idx} of session {row.session_id} already has a vote"
                raise wire.Refused(wire.Code.STALE, why) from None
        return True

    def has_vote(self, vote_id: str) -> bool:
        return self._one("SELECT 1 FROM votes WHERE vote_id = ?", (vote_id,)) is not None

    def votes(self, session_id: int) -> list[VoteRow]:
        rows = self._all(
            "SELECT vote_id, session_id, idx, kind, x_a, x_b, pref, optimized_is_a, created FROM votes WHERE session_id = ? ORDER BY idx",
            (session_id,),
        )
        return [
            VoteRow(r[0], r[1], r[2], r[3], json.loads(r[4]), json.loads(r[5]), r[6], None if r[7] is None else bool(r[7]), r[8])
            for r in rows
        ]

    def count_votes(self, session_id: int) -> int:
        return int(self._one("SELECT COUNT(*) FROM votes WHERE session_id = ?", (session_id,))[0])

"""A full disk, as processes: a recording stops cleanly and says so (the daemon keeps
assisting, and stops at SIGTERM as always), a session says the vote could not be stored and
loses nothing it had stored. The disk is a small tmpfs where this may mount one, else
RLIMIT_FSIZE in the commands (:class:`tests.helpers.SmallDisk`)."""

from __future__ import annotations

import signal
import sqlite3
import subprocess

import pytest
import zenoh

from exo_protocol import wire
from exo_protocol.recording.reader import info
from exo_protocol.zenoh_session import make_config
from tests.helpers import EXO, SmallDisk, communicate_or_stacks, wait_for


@pytest.mark.slow
def test_recordings_on_a_full_disk_stop_cleanly_and_the_daemon_keeps_assisting(tmp_path, endpoint):
    with SmallDisk(tmp_path / "disk", 250_000) as disk:
        daemon = subprocess.Popen([EXO, "daemon", "sim", "--network", "--listen", endpoint, "--pace", "2", "--duration", "0",
                                   "--record", str(disk.dir / "exo.mcap")],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=disk.preexec)  # fmt: skip
        statuses: list[wire.Status] = []
        z = zenoh.open(make_config("peer", [], [endpoint], False, 3000, None))
        try:
            z.declare_subscriber(wire.keys("exo1").status, lambda s: statuses.append(wire.decode_as(s.payload.to_bytes(), wire.Status)))
            assert daemon.stdout is not None and daemon.stdout.readline().startswith("exo daemon:")
            laptop = subprocess.run([EXO, "recording", "run", "--out", str(disk.dir / "laptop.mcap"), "--connect", endpoint,
                                     "--duration", "90"], capture_output=True, text=True, timeout=120, preexec_fn=disk.preexec)  # fmt: skip
            assert laptop.returncode == 2, laptop.stdout + laptop.stderr
            assert "Traceback" not in laptop.stderr + laptop.stdout, laptop.stderr
            last = laptop.stderr.strip().splitlines()[-1]
            assert last.startswith("error: ") and "recording stopped" in last and "laptop.mcap" in last, laptop.stderr

            def stopped_and_assisting() -> bool:
                seen = [i for i, s in enumerate(statuses) if any("recording stopped" in e for e in s.events)]
                return bool(seen) and any(s.state == "assist" for s in statuses[seen[0] + 1 :])

            wait_for(stopped_and_assisting, timeout=60, what="the daemon's recording stopped, the daemon still assisting")
            daemon.send_signal(signal.SIGTERM)
            out, err = communicate_or_stacks(daemon, 30)
        finally:
            z.close()
            if daemon.poll() is None:
                daemon.kill()
        assert daemon.returncode == 0, err
        assert "Traceback" not in err and "shutdown complete" in out, err
        assert "recording stopped" in err and "went on assisting" in err, err
        for name in ("exo.mcap", "laptop.mcap"):
            st = info(disk.dir / name)
            assert not st.complete and st.truncated and st.messages > 0 and "byte" in st.problem, (disk.kind, st)


def _votes(db) -> list[tuple[str, int]]:
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
        return c.execute("SELECT vote_id, idx FROM votes ORDER BY idx").fetchall()


@pytest.mark.slow
def test_a_session_on_a_full_disk_says_the_vote_was_not_stored_and_loses_nothing(daemon, endpoint, tmp_path):
    with SmallDisk(tmp_path / "disk", 4_000_000) as disk:
        db = disk.dir / "s.db"
        cmd = [EXO, "session", "--store", str(db), "run", "--add-wearer", "--wearer", "kim", "--speed", "1.0", "--simulated-wearer",
               "7", "--votes", "3", "--validation", "1", "--strides", "1", "--connect", endpoint, "--quiet"]  # fmt: skip
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            wait_for(lambda: db.exists() and len(_safe_votes(db)) >= 2, timeout=90, what="2 votes stored")
            if disk.kind == "tmpfs":  # the disk fills up under the running session
                disk.fill_up()
                _, err = communicate_or_stacks(proc, 120)
                full = subprocess.CompletedProcess(cmd, proc.returncode, "", err)
            else:  # RLIMIT_FSIZE is set at a process's start: the next start finds no room
                proc.send_signal(signal.SIGINT)
                communicate_or_stacks(proc, 30)
                disk.fill_up()
                before = _votes(db)
                full = subprocess.run(cmd, capture_output=True, text=True, timeout=120, preexec_fn=disk.preexec)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert full.returncode == 2, full.stdout + full.stderr
        assert "Traceback" not in full.stderr and "OperationalError" not in full.stderr, full.stderr
        line = full.stderr.strip().splitlines()[-1]
        assert line.startswith("error: ") and "cannot be written" in line and "intact" in line, line
        if disk.kind == "tmpfs":  # the next vote found the disk full: said so, with what is stored
            before = _votes(db)
            assert "the vote could not be stored" in line and f"{len(before)} votes are stored" in line, line
        assert [idx for _, idx in before] == list(range(len(before))) and len(before) >= 2
        assert _votes(db) == before  # nothing lost, nothing half-written
        disk.free()
        check = subprocess.run([EXO, "session", "--store", str(db), "check"], capture_output=True, text=True, timeout=60)
        assert check.returncode == 0, check.stdout + check.stderr  # the store is whole
        assert _votes(db) == before


def _safe_votes(db) -> list[tuple[str, int]]:
    try:
        return _votes(db)
    except sqlite3.Error:
        return []


def test_small_disk_is_what_it_says(tmp_path):
    """The helper itself: the disk refuses a write past its room, in a child."""
    with SmallDisk(tmp_path / "d", 64_000) as disk:
        res = subprocess.run(["python3", "-c", f"open({str(disk.dir / 'x')!r}, 'wb').write(b'0' * 200_000)"],
                             capture_output=True, text=True, preexec_fn=disk.preexec)  # fmt: skip
        assert res.returncode != 0 and ("No space left" in res.stderr or "File too large" in res.stderr), (disk.kind, res.stderr)

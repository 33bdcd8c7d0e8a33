"""An outdoor walk's on-exo recording comes home: listed, fetched in chunks, resumed after a cut,
checked by size and SHA-256; names that are paths, links and the file being written are refused."""

import base64
import hashlib
import json
import logging
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from exo_bench.link_emulator import Link, LinkEmulator, LinkShape
from exo_daemon.network.recordings import MAX_LISTED, RecordingShelf
from exo_protocol import wire
from exo_protocol.zenoh_guard import queryable
from exo_protocol.zenoh_session import open_zenoh
from tests.helpers import EXO, RunningDaemon, SmallDisk, free_port, wait_for

SIZE = 300_000


@pytest.fixture
def shelf_dir(tmp_path):
    d = tmp_path / "exo-recordings"
    d.mkdir()
    (d / "walk-1.mcap").write_bytes(os.urandom(SIZE))
    (d / "notes.txt").write_text("not a recording")
    secret = tmp_path / "secret.mcap"
    secret.write_text("outside the folder")
    (d / "link.mcap").symlink_to(secret)
    return d


@pytest.fixture
def exo(shelf_dir, tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with RunningDaemon(endpoint, tmp_path / "profiles.yaml", recordings_folder=str(shelf_dir)) as d:
        yield d, endpoint


def fetch(endpoint: str, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([EXO, "recording", "fetch", "--connect", endpoint, *args], capture_output=True, text=True, timeout=timeout)


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.slow
def test_list_then_fetch_resuming_a_part_then_again_is_a_no_op(exo, shelf_dir, tmp_path):
    _, endpoint = exo
    listed = fetch(endpoint, "--list")
    assert listed.returncode == 0, listed.stderr
    assert "walk-1.mcap" in listed.stdout and "link.mcap" not in listed.stdout and "notes.txt" not in listed.stdout
    home = tmp_path / "study"
    home.mkdir()
    src = shelf_dir / "walk-1.mcap"
    (home / "walk-1.mcap.part").write_bytes(src.read_bytes()[:100_000])  # a fetch cut short
    res = fetch(endpoint, "walk-1.mcap", "--to", str(home))
    assert res.returncode == 0, res.stderr
    assert f"{SIZE} bytes, SHA-256 checked ({SIZE - 100_000} bytes fetched, resumed)" in res.stdout
    assert sha(home / "walk-1.mcap") == sha(src) and not (home / "walk-1.mcap.part").exists()
    again = fetch(endpoint, "walk-1.mcap", "--to", str(home))
    assert again.returncode == 0 and "already here, identical" in again.stdout


@pytest.mark.slow
def test_a_part_that_is_not_the_exos_file_fails_its_check_and_is_kept(exo, tmp_path):
    _, endpoint = exo
    home = tmp_path / "study"
    home.mkdir()
    (home / "walk-1.mcap.part").write_bytes(b"\0" * 1000)
    res = fetch(endpoint, "walk-1.mcap", "--to", str(home), "--quiet")
    assert res.returncode == 1 and "SHA-256" in res.stderr and "kept" in res.stderr
    assert (home / "walk-1.mcap.part").stat().st_size == SIZE and not (home / "walk-1.mcap").exists()
    (home / "walk-1.mcap.part").unlink()
    (home / "walk-1.mcap").write_text("someone else's file")
    clash = fetch(endpoint, "walk-1.mcap", "--to", str(home), "--quiet")
    assert clash.returncode == 3 and "exists and is not the exo's" in clash.stderr
    assert (home / "walk-1.mcap").read_text() == "someone else's file"


@pytest.mark.slow
def test_a_cut_link_leaves_the_part_and_the_same_command_resumes(exo, shelf_dir, tmp_path):
    """Through the link emulator at 256 kbit/s down: the link is cut mid-fetch, the fetch gives up
    (exit 3) with the part kept, and once the link is back the same command finishes it."""
    d, endpoint = exo
    port = int(endpoint.rsplit(":", 1)[1])
    home = tmp_path / "study"
    home.mkdir()
    part = home / "walk-1.mcap.part"
    with LinkEmulator(Link(LinkShape(0.05), LinkShape(0.05, rate_bps=256e3)), ("127.0.0.1", port)) as link:
        far = f"tcp/127.0.0.1:{link.port}"
        proc = subprocess.Popen(
            [EXO, "recording", "fetch", "--connect", far, "walk-1.mcap", "--to", str(home), "--timeout", "3", "--quiet"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            wait_for(lambda: part.exists() and part.stat().st_size > 0 or proc.poll() is not None, 120.0, "the fetch under way")
            link.cut()
            _, err = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == 3, err
        assert "did not answer" in err and "Traceback" not in err
        have = part.stat().st_size
        assert 0 < have < SIZE
        link.restore()
        res = fetch(far, "walk-1.mcap", "--to", str(home), "--quiet")
    assert res.returncode == 0, res.stderr
    assert "resumed" in res.stdout and sha(home / "walk-1.mcap") == sha(shelf_dir / "walk-1.mcap")


def _ask(shelf: RecordingShelf, **kw) -> wire.Reply:
    return wire.decode_as(shelf.handle(wire.encode(wire.RecordingRequest(**kw))), wire.Reply)


def test_names_that_are_paths_or_links_the_file_being_written_and_offsets_past_the_end_are_refused(shelf_dir):
    writing = shelf_dir / "walk-2.mcap"
    writing.write_bytes(b"MCAP in progress")
    shelf = RecordingShelf(lambda: shelf_dir, lambda: writing)
    files = _ask(shelf, op="list").detail["files"]
    assert [(f["name"], f["writing"]) for f in files] == [("walk-1.mcap", False), ("walk-2.mcap", True)]
    for name in ("../secret.mcap", "/etc/passwd.mcap", "walk-1", ".hidden.mcap", "a/b.mcap", "x" * 130 + ".mcap"):
        raw = f'{{"v": {wire.PROTOCOL_VERSION}, "type": "recording_request", "op": "chunk", "name": "{name}"}}'.encode()
        with pytest.raises(wire.ProtocolError, match="name"):
            shelf.handle(raw)
    with pytest.raises(wire.Refused, match="not a regular file") as e:
        _ask(shelf, op="info", name="link.mcap")
    assert e.value.code is wire.Code.BAD_REQUEST
    with pytest.raises(wire.Refused, match="being recorded now") as e:
        _ask(shelf, op="chunk", name="walk-2.mcap")
    assert e.value.code is wire.Code.NOT_READY
    with pytest.raises(wire.Refused, match="no recording walk-9.mcap"):
        _ask(shelf, op="info", name="walk-9.mcap")
    with pytest.raises(wire.Refused, match="past the end"):
        _ask(shelf, op="chunk", name="walk-1.mcap", offset=SIZE + 1)
    last = _ask(shelf, op="chunk", name="walk-1.mcap", offset=SIZE - 10, length=100).detail
    assert len(base64.b64decode(last["data"])) == 10 and last["size"] == SIZE
    with pytest.raises(wire.ProtocolError, match="length"):
        wire.encode(wire.RecordingRequest(op="chunk", name="walk-1.mcap", length=wire.MAX_CHUNK_BYTES + 1))
    for i in range(MAX_LISTED):
        (shelf_dir / f"w{i:03d}.mcap").write_bytes(b"")
    listed = _ask(shelf, op="list").detail
    assert len(listed["files"]) == MAX_LISTED and listed["more"] is True
    with pytest.raises(wire.Refused, match="keeps no recordings"):
        RecordingShelf(lambda: None, lambda: None).handle(wire.encode(wire.RecordingRequest(op="list")))


@pytest.mark.parametrize(
    "argv, why",
    [
        (["--list", "walk-1.mcap"], "give a recording's NAME"),
        (["../x.mcap"], "not a recording's file name"),
        (["walk-1.mcap", "--to", "/etc/passwd"], "not a folder"),
        (["--list", "--device-id", "*"], "--device-id: a device id is"),
        (["--list", "--device-id", ""], "--device-id: a device id is"),
        (["walk-1.mcap", "--device-id", "exo1/"], "--device-id: a device id is"),
        (["walk-1.mcap", "--device-id", "exo#1"], "--device-id: a device id is"),
    ],
)
def test_bad_arguments_are_refused_before_any_network(argv, why):
    res = subprocess.run([EXO, "recording", "fetch", *argv], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and why in res.stderr and "Traceback" not in res.stderr


def test_a_to_folder_is_made_only_for_a_file_the_exo_has_and_one_that_cannot_be_is_exit_4(exo, tmp_path):
    _, endpoint = exo
    refused = fetch(endpoint, "nosuch.mcap", "--to", str(tmp_path / "h1" / "h2"))
    assert refused.returncode == 3 and not (tmp_path / "h1").exists(), refused.stderr
    res = fetch(endpoint, "walk-1.mcap", "--to", "/etc/passwd/study")
    assert res.returncode == 4 and "/etc/passwd/study: cannot make the folder" in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    long = fetch(endpoint, "walk-1.mcap", "--to", "a" * 300)  # a name longer than the file system takes
    assert long.returncode == 2 and "Traceback" not in long.stderr, long.stderr


@pytest.mark.slow
def test_a_part_that_is_a_link_or_a_folder_a_read_only_or_full_folder_end_in_one_line_and_write_nothing_elsewhere(exo, shelf_dir, tmp_path):
    """Exit 4 with the reason; a ``.part`` link is not written through; a full disk keeps what
    came, and once there is room the same command resumes."""
    _, endpoint = exo
    outside = tmp_path / "someone-elses.txt"
    outside.write_text("keep me")
    cases = {"link": lambda p: p.symlink_to(outside), "dangling": lambda p: p.symlink_to(tmp_path / "none"), "folder": lambda p: p.mkdir()}
    for case, make in cases.items():
        home = tmp_path / case
        home.mkdir()
        make(home / "walk-1.mcap.part")
        res = fetch(endpoint, "walk-1.mcap", "--to", str(home), "--quiet")
        assert res.returncode == 4 and "walk-1.mcap.part is a" in res.stderr and "Traceback" not in res.stderr, (case, res.stderr)
        assert not (home / "walk-1.mcap").exists()
    assert outside.read_text() == "keep me"
    ro = tmp_path / "read-only"
    ro.mkdir()
    mount = ["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(ro)]
    mounted = os.geteuid() == 0 and shutil.which("mount") is not None and subprocess.run(mount).returncode == 0
    if not mounted:
        ro.chmod(0o555)
    try:
        res = fetch(endpoint, "walk-1.mcap", "--to", str(ro), "--quiet")
    finally:
        if mounted:
            subprocess.run(["umount", "-l", str(ro)])
    assert res.returncode == 4 and "walk-1.mcap.part: " in res.stderr and "Traceback" not in res.stderr, res.stderr
    with SmallDisk(tmp_path / "small", 100_000) as disk:
        res = subprocess.run(
            [EXO, "recording", "fetch", "--connect", endpoint, "walk-1.mcap", "--to", str(disk.dir), "--quiet"],
            capture_output=True, text=True, timeout=120, preexec_fn=disk.preexec,
        )  # fmt: skip
        assert res.returncode == 4 and "what was fetched is kept" in res.stderr and "Traceback" not in res.stderr, res.stderr
        assert 0 < (disk.dir / "walk-1.mcap.part").stat().st_size < SIZE
        if disk.kind == "tmpfs":
            subprocess.run(["mount", "-o", "remount,size=1m", str(disk.dir)], check=True)
        else:
            disk.free()
        again = fetch(endpoint, "walk-1.mcap", "--to", str(disk.dir), "--quiet")
        assert again.returncode == 0 and "resumed" in again.stdout, again.stderr
        assert sha(disk.dir / "walk-1.mcap") == sha(shelf_dir / "walk-1.mcap")


@pytest.mark.slow
def test_a_recordings_folder_that_is_a_file_is_refused_saying_so_over_zenoh(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    not_a_folder = tmp_path / "recordings"
    not_a_folder.write_text("a file where the folder should be")
    with RunningDaemon(endpoint, tmp_path / "profiles.yaml", recordings_folder=str(not_a_folder)):
        for args in (["walk-1.mcap", "--to", str(tmp_path)], ["--list"]):
            res = fetch(endpoint, *args, "--quiet")
            assert res.returncode == 3 and "cannot be read: Not a directory" in res.stderr, res.stderr
            assert "internal" not in res.stderr


class HostileExo:
    """A Zenoh peer answering ``cmd/recording`` with whatever ``answer(request)`` makes."""

    def __init__(self, answer) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.answer = answer

    def __enter__(self):
        self.z = open_zenoh("peer", [self.endpoint], [], False, 3000)
        handler = lambda payload: self.answer(wire.decode_as(payload, wire.RecordingRequest))  # noqa: E731
        self.q = self.z.declare_queryable(wire.keys("exo1").recording, queryable(handler, logging.getLogger("hostile"), "cmd/recording"))
        return self

    def __exit__(self, *exc):
        self.q.undeclare()
        self.z.close()


def test_an_exo_answering_nonsense_gets_a_one_line_error_and_its_names_are_not_printed(tmp_path):
    def answer(req: wire.RecordingRequest) -> bytes:
        if req.op == "list":
            files = [{"name": "walk-1.mcap", "size": 10}, {"name": "\x1b[2Jevil.mcap", "size": 1}, {"name": "x.mcap", "size": "9"}, "junk"]
            return wire.ok_reply(op="list", folder="/", files=files, more=True)
        return wire.ok_reply(op="info", name=req.name, size="lots", sha256="not a hash")

    with HostileExo(answer) as h:
        listed = fetch(h.endpoint, "--list")
        got = fetch(h.endpoint, "walk-1.mcap", "--to", str(tmp_path), "--quiet")
    assert listed.returncode == 0 and "walk-1.mcap" in listed.stdout, listed.stderr
    assert "\x1b" not in listed.stdout and "evil" not in listed.stdout and "x.mcap" not in listed.stdout
    assert "and more: the exo lists the first" in listed.stdout
    assert got.returncode == 3 and "is not a size and a SHA-256" in got.stderr and "Traceback" not in got.stderr, got.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_chunk_longer_than_the_file_is_refused_not_appended(tmp_path):
    data = os.urandom(1000)

    def answer(req: wire.RecordingRequest) -> bytes:
        if req.op == "info":
            return wire.ok_reply(op="info", name=req.name, size=len(data), sha256=hashlib.sha256(data).hexdigest())
        blob = base64.b64encode(data + data).decode()  # twice what the file holds
        return wire.ok_reply(op="chunk", name=req.name, offset=req.offset, size=len(data), data=blob)

    with HostileExo(answer) as h:
        res = fetch(h.endpoint, "walk-1.mcap", "--to", str(tmp_path), "--quiet")
    assert res.returncode == 3 and "changed on the exo" in res.stderr, res.stderr
    assert json.dumps(sorted(p.name for p in tmp_path.iterdir())) == '["walk-1.mcap.part"]'
    assert (tmp_path / "walk-1.mcap.part").stat().st_size == 0


def test_a_large_recordings_sha256_is_computed_off_the_answering_thread_and_kept_while_the_file_is_unchanged(tmp_path):
    from exo_daemon.network.recordings import HASH_INLINE_BYTES

    folder = tmp_path / "exo-recordings"
    folder.mkdir()
    big = folder / "walk-big.mcap"
    big.write_bytes(os.urandom(HASH_INLINE_BYTES + 300_000))
    (folder / "walk-small.mcap").write_bytes(b"small walk")
    shelf = RecordingShelf(lambda: folder, lambda: None)
    small = _ask(shelf, op="info", name="walk-small.mcap")  # a small file: at once
    assert small.detail["sha256"] == hashlib.sha256(b"small walk").hexdigest()
    with pytest.raises(wire.Refused, match=r"computing the SHA-256 of walk-big.mcap: \d+ % of 4.5 MB") as first:
        _ask(shelf, op="info", name="walk-big.mcap")
    assert first.value.code == wire.Code.NOT_READY

    def answered() -> wire.Reply | None:
        try:
            return _ask(shelf, op="info", name="walk-big.mcap")
        except wire.Refused:
            return None

    wait_for(lambda: answered() is not None, what="the hash of the large file")
    assert answered().detail == {"op": "info", "name": "walk-big.mcap", "size": big.stat().st_size, "sha256": sha(big)}
    with big.open("ab") as f:  # the file changes: its old hash is not given for it
        f.write(b"more")
    with pytest.raises(wire.Refused, match="computing the SHA-256"):
        _ask(shelf, op="info", name="walk-big.mcap")
    wait_for(lambda: answered() is not None, what="the hash of the changed file")
    assert answered().detail["sha256"] == sha(big)


@pytest.mark.slow
def test_fetching_a_large_recording_waits_for_the_exos_hash_then_checks_it(tmp_path):
    from exo_daemon.network.recordings import HASH_INLINE_BYTES

    folder = tmp_path / "exo-recordings"
    folder.mkdir()
    src = folder / "walk-long.mcap"
    src.write_bytes(os.urandom(HASH_INLINE_BYTES + 200_000))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    home = tmp_path / "study"
    home.mkdir()
    with RunningDaemon(endpoint, tmp_path / "profiles.yaml", recordings_folder=str(folder)):
        res = fetch(endpoint, "walk-long.mcap", "--to", str(home))
    assert res.returncode == 0, res.stderr
    assert "computing the SHA-256 of walk-long.mcap" in res.stderr  # said once, while it waited
    assert res.stderr.count("computing the SHA-256") == 1
    assert sha(home / "walk-long.mcap") == sha(src) and "SHA-256 checked" in res.stdout


def test_a_file_that_grows_while_it_is_hashed_is_hashed_as_it_was_when_its_size_was_taken(tmp_path):
    from exo_protocol.digest import sha256_of

    path = tmp_path / "walk.mcap"
    path.write_bytes(b"a" * 3_000_000)
    with path.open("rb") as f:
        size = os.fstat(f.fileno()).st_size
        with path.open("ab") as grow:
            grow.write(b"b" * 5_000_000)
        assert sha256_of(f, limit=size) == (3_000_000, hashlib.sha256(b"a" * 3_000_000).hexdigest())


@pytest.mark.slow
def test_record_every_run_records_each_daemon_run_into_the_folder_the_laptop_fetches_from(tmp_path):
    """Under systemd `exo daemon run` takes no --record: ``network.record_every_run`` records
    each run into ``recordings_folder``, one file a run, which ``exo recording fetch`` lists and
    brings home once the run has ended; without the folder the setting is refused by name."""
    import yaml

    from exo_protocol.recording.reader import info
    from tests.helpers import ExoProc

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    folder, rec = tmp_path / "config", tmp_path / "var-lib-exo-pbbo"
    shutil.copytree(Path(__file__).resolve().parents[2] / "config", folder)
    exo_yaml = folder / "exo.yaml"
    d = yaml.safe_load(exo_yaml.read_text())
    d["network"] |= {"listen": [endpoint], "lease_ms": 1000, "record_every_run": True, "recordings_min_free_mb": 0}  # any disk
    exo_yaml.write_text(yaml.safe_dump(d, sort_keys=False))
    bad = subprocess.run([EXO, "check-config", "--config", str(folder)], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "record_every_run" in bad.stdout + bad.stderr and "recordings_folder" in bad.stdout + bad.stderr
    d["network"]["recordings_folder"] = str(rec)
    exo_yaml.write_text(yaml.safe_dump(d, sort_keys=False))

    def one_run(before: int, *extra: str) -> list[str]:
        daemon = ExoProc("daemon", "run", "--config", str(folder), *extra)
        try:
            wait_for(lambda: any(ln.startswith("exo daemon:") for ln in daemon.lines) or daemon.p.poll() is not None, 60, "the start")
            if not extra:
                wait_for(lambda: rec.is_dir() and len(list(rec.glob("*.mcap"))) > before, 30, "this run's recording")
            start = next(ln for ln in daemon.lines if ln.startswith("exo daemon:"))
            assert f", recording to {extra[-1] if extra else f'{rec}/exo1-'}" in start, start  # the start line names the file
        finally:
            assert daemon.stop() == 0, daemon.text()
        return daemon.lines

    one_run(0)
    one_run(1)
    own = tmp_path / "own.mcap"  # --record names the run's file: the folder gets none, and the daemon says so
    lines = one_run(2, "--record", str(own))
    assert any(ln.startswith(f"note: --record {own} records this run") and str(rec) in ln for ln in lines), lines
    assert info(own).complete
    names = sorted(p.name for p in rec.glob("*.mcap"))
    assert len(names) == 2 and all(re.fullmatch(r"exo1-\d{8}T\d{6}Z(-\d+)?\.mcap", n) for n in names), names
    assert all(info(rec / n).complete for n in names)
    with RunningDaemon(endpoint, tmp_path / "profiles.yaml", recordings_folder=str(rec)):  # the exo serving them
        listed = fetch(endpoint, "--list")
        assert listed.returncode == 0 and all(n in listed.stdout for n in names), listed.stdout + listed.stderr
        got = fetch(endpoint, names[0], "--to", str(tmp_path / "home"))
        assert got.returncode == 0, got.stdout + got.stderr
    assert sha(tmp_path / "home" / names[0]) == sha(rec / names[0])


class NodeStub:
    """What the recorder's start asks of the daemon's node."""

    def __init__(self) -> None:
        self.warnings: list[str] = []
        self.recorder = None

    def event(self, *_a: object) -> None:
        pass


def test_the_folder_keeps_within_its_bound_removing_only_this_exos_oldest_runs(tmp_path):
    """Oldest first by the name's UTC start (and -N); never another exo's, another name's, a
    link (nor what it points at) or a folder; a bound the files fit removes nothing."""
    from exo_daemon.network.recordings_quota import prune_recordings

    folder = tmp_path / "recs"
    folder.mkdir()
    mine = ["exo1-20261224T080000Z.mcap", "exo1-20261224T080000Z-2.mcap", "exo1-20261224T080000Z-10.mcap", "exo1-20261225T070000Z.mcap"]
    others = ["exo10-20261201T000000Z.mcap", "walk.mcap", "exo1-20261201T000000Z.mcap.part", "exo1-2026.mcap"]
    others += [
        "exo1-20261201T000000Z-00.mcap",
        "exo1-20261201T000000Z-1.mcap",
        "exo1-\uff12\uff10\uff12\uff16\uff11\uff12\uff10\uff11T000000Z.mcap",
    ]
    for i, name in enumerate(mine + others):
        (folder / name).write_bytes(b"x" * (400_000 + i))
    target = tmp_path / "precious.mcap"
    target.write_bytes(b"y" * 900_000)
    (folder / "exo1-20261101T000000Z.mcap").symlink_to(target)  # the oldest name of all, but a link
    (folder / "exo1-20261102T000000Z.mcap").mkdir()
    before = sorted(p.name for p in folder.iterdir())
    assert prune_recordings(folder, "exo1", 2.0).removed == []  # 1.6 MB of this exo's runs fit 2 MB
    assert sorted(p.name for p in folder.iterdir()) == before
    removed = prune_recordings(folder, "exo1", 0.5).removed  # the newest alone fits
    assert [r.name for r in removed] == mine[:3] and [r.size for r in removed] == [400_000, 400_001, 400_002]
    assert {r.why for r in removed} == {"size"}
    assert sorted(p.name for p in folder.iterdir()) == sorted(set(before) - set(mine[:3]))
    assert target.read_bytes() == b"y" * 900_000
    assert prune_recordings(tmp_path / "not-yet", "exo1", 1.0).removed == []  # the first run makes the folder


def test_a_run_start_keeps_the_folder_within_its_bound_and_says_what_went(tmp_path, capsys):
    from exo_daemon.cli import RunPlan, _start_recorder
    from exo_daemon.settings import ExoConfig, load_exo_config
    from exo_protocol.config_loader import build, to_dict

    d = to_dict(load_exo_config())
    folder = tmp_path / "recs"
    d["network"] |= {"record_every_run": True, "recordings_folder": str(folder), "recordings_keep_mb": 0.5, "recordings_min_free_mb": 0}
    cfg = build(ExoConfig, d)
    folder.mkdir()
    for name in ("exo1-20261224T080000Z.mcap", "exo1-20261224T090000Z.mcap"):
        (folder / name).write_bytes(b"x" * 300_000)

    record = folder / "exo1-20261224T100000Z.mcap"
    plan = RunPlan(cfg, None, tmp_path / "profiles.yaml", "off", False, True, None, record=record, record_each_run=True)  # type: ignore[arg-type]
    node = NodeStub()
    rec = _start_recorder(plan, node)  # type: ignore[arg-type]
    assert rec is not None
    rec.close()
    out = capsys.readouterr().out
    assert "recordings: removed exo1-20261224T080000Z.mcap (0.3 MB), the oldest beyond network.recordings_keep_mb (0.5 MB)" in out
    assert sorted(p.name for p in folder.iterdir()) == ["exo1-20261224T090000Z.mcap", "exo1-20261224T100000Z.mcap"]
    assert node.warnings == ["removed 1 old run recording(s), 0.3 MB, to keep within network.recordings_keep_mb (0.5 MB)"]


def test_a_run_start_leaves_the_disk_room_removing_the_oldest_runs_and_warns_when_it_cannot(tmp_path, capsys, monkeypatch):
    """The floor counts what each removal frees on the disk (its blocks; nothing for a file
    with another link), asking the disk's free space once; beside the size bound, each
    removal says which of the two it was for; short of room with nothing left, a warning."""
    from exo_daemon import cli
    from exo_daemon.network import recordings_quota
    from exo_daemon.network.recordings_quota import MB, prune_recordings

    folder = tmp_path / "recs"
    folder.mkdir()
    names = [f"exo1-20261224T0{h}0000Z.mcap" for h in (6, 7, 8, 9)]
    for name in names:
        (folder / name).write_bytes(b"x" * 400_000)
    os.link(folder / names[1], tmp_path / "kept-elsewhere.mcap")  # removing names[1] frees nothing
    (folder / "someone-elses.bin").write_bytes(b"y" * 700_000)
    blocks = (folder / names[0]).stat().st_blocks * 512  # what one removal frees (about 0.4 MB)
    asked: list[Path] = []

    def free(p: Path) -> int:
        asked.append(p)
        return int(0.5 * MB)

    done = prune_recordings(folder, "exo1", None, min_free_mb=0.5 + 1.5 * blocks / MB, free=free)
    assert [r.name for r in done.removed] == names[:3] and {r.why for r in done.removed} == {"room"}  # the linked one freed nothing
    assert done.short == 0 and done.left == 1 and done.free == int(0.5 * MB) and len(asked) == 1
    assert (folder / "someone-elses.bin").exists() and (tmp_path / "kept-elsewhere.mcap").exists()
    done = prune_recordings(folder, "exo1", None, min_free_mb=100.0, free=free)
    assert [r.name for r in done.removed] == names[3:] and done.left == 0 and done.short > 99 * MB

    for name in names[:2]:  # the size bound and the floor together, through the run's start
        (folder / name).write_bytes(b"x" * 400_000)
    monkeypatch.setattr(recordings_quota, "free_bytes", lambda p: int(0.5 * MB))
    node = NodeStub()
    cli._keep_folder_within(folder, "exo1", 0.5, 50.0, node)  # type: ignore[arg-type]
    out = capsys.readouterr()
    assert f"recordings: removed {names[0]} (0.4 MB), the oldest beyond network.recordings_keep_mb (0.5 MB)" in out.out
    assert (
        f"recordings: removed {names[1]} (0.4 MB), the oldest, to leave 50 MB free on the disk (network.recordings_min_free_mb)" in out.out
    )
    settings = "network.recordings_keep_mb (0.5 MB) and network.recordings_min_free_mb (50 MB)"
    short = f"the disk holding {folder} had 0 MB free, less than network.recordings_min_free_mb (50 MB)"
    assert node.warnings == [
        f"removed 2 old run recording(s), 0.8 MB, to keep within {settings}",
        f"{short}, and none of this exo's run recordings is left to remove",
    ]
    assert "the run records anyway" in out.err

    (folder / names[2]).write_bytes(b"x" * 400_000)  # the floor alone (no size bound), through the run's start
    node = NodeStub()
    cli._keep_folder_within(folder, "exo1", None, 50.0, node)  # type: ignore[arg-type]
    room = "the oldest, to leave 50 MB free on the disk (network.recordings_min_free_mb)"
    assert f"recordings: removed {names[2]} (0.4 MB), {room}" in capsys.readouterr().out
    assert node.warnings[0] == "removed 1 old run recording(s), 0.4 MB, to keep within network.recordings_min_free_mb (50 MB)"


def test_each_run_gets_a_file_of_its_own_never_through_a_link_and_none_left_empty(tmp_path):
    """Two runs in the same second, and a link planted under a run's name: each run's file is
    made exclusively, so neither writes the other's nor through the link."""
    from exo_daemon.cli import start_recording
    from exo_protocol.recording.reader import info

    folder = tmp_path / "recs"
    base = folder / "exo1-20261224T030000Z.mcap"
    one = start_recording(base, {"device_id": "exo1"}, each_run=True)
    two = start_recording(base, {"device_id": "exo1"}, each_run=True)
    outside = tmp_path / "victim.mcap"
    (folder / "exo1-20261224T030000Z-3.mcap").symlink_to(outside)
    three = start_recording(base, {"device_id": "exo1"}, each_run=True)
    for r in (one, two, three):
        r.close()
    assert [r.path.name for r in (one, two, three)] == [base.name, base.stem + "-2.mcap", base.stem + "-4.mcap"]
    assert all(info(r.path).complete for r in (one, two, three)) and not outside.exists()


@pytest.mark.slow
def test_a_run_that_cannot_start_its_recording_leaves_no_empty_file(tmp_path):
    from exo_daemon.cli import start_recording

    with SmallDisk(tmp_path / "disk", 64 * 1024) as disk:
        if disk.kind != "tmpfs":
            pytest.skip("needs a tmpfs (root) to fill this process's own disk")
        disk.fill_up()
        with pytest.raises(OSError, match="cannot be written"):
            start_recording(disk.dir / "exo1-20261224T030000Z.mcap", {}, each_run=True)
        assert sorted(p.name for p in disk.dir.iterdir()) == ["filler"]


@pytest.mark.parametrize(
    ("key", "value", "why"),
    [
        ("recordings_folder", "recs/walks", "network.recordings_folder: expected an absolute path"),
        ("recordings_folder", "~/recs", "network.recordings_folder: expected an absolute path"),
        ("recordings_folder", "/var/lib/exo\x1b[31m", "network.recordings_folder: expected a folder's path"),
        ("recordings_keep_mb", 0, "network.recordings_keep_mb"),
        ("recordings_keep_mb", "lots", "network.recordings_keep_mb"),
        ("recordings_keep_mb", True, "network.recordings_keep_mb"),
        ("recordings_min_free_mb", -1, "network.recordings_min_free_mb"),
    ],
)
def test_a_recordings_folder_the_daemon_could_not_use_as_meant_is_refused_by_name(tmp_path, key, value, why):
    import yaml

    folder = tmp_path / "config"
    shutil.copytree(Path(__file__).resolve().parents[2] / "config", folder)
    d = yaml.safe_load((folder / "exo.yaml").read_text())
    d["network"][key] = value
    (folder / "exo.yaml").write_text(yaml.safe_dump(d))
    res = subprocess.run([EXO, "check-config", "--config", str(folder)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and why in res.stdout + res.stderr, res.stdout + res.stderr
    assert "\x1b" not in res.stdout + res.stderr

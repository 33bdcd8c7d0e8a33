"""An outdoor walk's on-exo recording comes home: listed, fetched in chunks, resumed after a cut,
checked by size and SHA-256; names that are paths, links and the file being written are refused."""

import base64
import hashlib
import os
import subprocess
from pathlib import Path

import pytest

from exo_bench.link_emulator import Link, LinkEmulator, LinkShape
from exo_daemon.network.recordings import RecordingShelf
from exo_protocol import wire
from tests.helpers import EXO, RunningDaemon, free_port, wait_for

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
    with pytest.raises(wire.Refused, match="keeps no recordings"):
        RecordingShelf(lambda: None, lambda: None).handle(wire.encode(wire.RecordingRequest(op="list")))


@pytest.mark.parametrize(
    "argv, why",
    [
        (["--list", "walk-1.mcap"], "give a recording's NAME"),
        (["../x.mcap"], "not a recording's file name"),
        (["walk-1.mcap", "--to", "/nonexistent/folder"], "not a folder"),
    ],
)
def test_bad_arguments_are_refused_before_any_network(argv, why):
    res = subprocess.run([EXO, "recording", "fetch", *argv], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and why in res.stderr and "Traceback" not in res.stderr

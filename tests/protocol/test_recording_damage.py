"""Damaged recordings: a file cut anywhere (its last byte included) or with bytes flipped is
never read as complete and never gives a traceback: either the data, said to be cut or
corrupt at a byte, or one line naming the file and that byte."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from exo_protocol import wire
from exo_protocol.recording.reader import RecordingError, info, iter_records
from exo_protocol.recording.recorder import Recorder
from tests.helpers import EXO


def _rows(n: int, t0: float) -> list[list[float | None]]:
    return [[t0 + 0.005 * i, 10.0 + i, 1.1, 1.0] + [0.1] * 14 + [None, 0.3, -0.3] for i in range(n)]


@pytest.fixture(scope="module", params=["zstd", "none"])
def whole(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, int]:
    p = tmp_path_factory.mktemp("rec") / f"whole-{request.param}.mcap"
    with Recorder(p, threaded=False, chunk_bytes=4096, compression=request.param, metadata={"device_id": "exo1"}) as rec:
        for k in range(30):
            rec.record(wire.Telemetry(columns=wire.TELEMETRY_COLUMNS, rows=_rows(10, k * 0.05), clock_t=k * 0.05, clock_wall=k * 0.05))
        rec.mark_condition("Assist On", "start", wearer="kim", t_wall=1.0)
    st_ = info(p)
    assert st_.complete and not st_.truncated
    return p.read_bytes(), st_.messages


BYTE = re.compile(r"byte \d+")


def _read(path: Path, size: int, original: int) -> None:
    """The reader's verdict on a damaged file: data said to be cut at a byte, or one clear line."""
    try:
        st_ = info(path)
        n = sum(1 for _ in iter_records(path))
    except RecordingError as err:
        text = str(err)
        assert "\n" not in text and text.startswith(str(path)), text
        assert BYTE.search(text) or "not an MCAP recording" in text, text
        return
    assert not st_.complete, "a damaged file was read as complete"
    assert st_.truncated and BYTE.search(st_.problem), st_.problem
    assert 0 <= st_.stop_byte <= size and st_.messages <= original and n >= 0


def test_a_file_missing_only_its_last_byte_is_cut_and_says_what_was_recovered(whole, tmp_path):
    raw, messages = whole
    p = tmp_path / "last-byte.mcap"
    p.write_bytes(raw[:-1])
    st_ = info(p)
    assert not st_.complete and st_.truncated and st_.messages == messages
    assert st_.stop_byte == len(raw) - 8, st_  # the closing magic starts there
    res = subprocess.run([EXO, "recording", "info", str(p)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and "Traceback" not in res.stderr, res.stderr
    first = res.stdout.splitlines()[0]
    assert f"TRUNCATED at byte {len(raw) - 8} of {len(raw) - 1}" in first and f"{messages} messages" in first, first
    assert "complete (closed cleanly)" not in res.stdout
    # bytes after a whole recording are not a clean close either
    tail = tmp_path / "tail.mcap"
    tail.write_bytes(raw + b"\0\0\0")
    st_ = info(tail)
    assert not st_.complete and st_.truncated and "3 bytes follow" in st_.problem and st_.messages == messages


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_cuts_and_flipped_bytes_give_the_data_or_a_line_naming_the_byte(whole, tmp_path, data):
    raw, messages = whole
    b = bytearray(raw)
    for _ in range(data.draw(st.integers(0, 4), label="flips")):
        i = data.draw(st.integers(0, len(b) - 1), label="at")
        b[i] ^= data.draw(st.integers(1, 255), label="xor")
    if data.draw(st.booleans(), label="cut"):
        b = b[: data.draw(st.integers(0, len(b) - 1), label="cut at")]
    if bytes(b) == raw:
        return
    p = tmp_path / "damaged.mcap"
    p.write_bytes(bytes(b))
    _read(p, len(b), messages)


@pytest.mark.slow
def test_odd_paths_get_one_line_each(tmp_path):
    """A file that cannot be read, a folder or a full device as the output: one line, rc 2."""
    folder = tmp_path / "folder"
    folder.mkdir()
    runs = [
        [EXO, "recording", "info", "/proc/self/mem"],
        [EXO, "recording", "run", "--out", str(folder), "--overwrite", "--connect", "tcp/127.0.0.1:9", "--duration", "0.5"],
        [EXO, "recording", "run", "--out", "/dev/full", "--overwrite", "--connect", "tcp/127.0.0.1:9", "--duration", "0.5"],
    ]
    for cmd in runs:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
        errors = [ln for ln in res.stderr.splitlines() if "error: " in ln]  # after argparse's usage lines, if it refused
        assert len(errors) == 1 and (res.stderr.startswith("error: ") or res.stderr.startswith("usage: ")), res.stderr

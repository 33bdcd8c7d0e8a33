"""Slips on the command line (issue 28): a port out of range, an id SQLite cannot hold, a file or
folder that cannot be written, a number that is not finite or cannot be: each is refused at the
start by the shared argparse types (:mod:`exo_protocol.arguments`), one line naming the option,
exit status 2, nothing written and nothing left running."""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from exo_protocol import arguments

EXO = str(Path(sys.executable).with_name("exo"))
NOWHERE = "tcp/127.0.0.1:1"  # nothing listens there: a command that got past its arguments fails later, differently


def run_in(folder: Path, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([EXO, *args], cwd=folder, capture_output=True, text=True, timeout=timeout,
                          env=os.environ | {"PYTHONUNBUFFERED": "1"})  # fmt: skip


def tree(folder: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(folder)): (p.lstat().st_mode, p.lstat().st_size) for p in folder.rglob("*")}


SLIPS = [
    # the issue's own
    (["session", "--store", "s.db", "show", "99999999999999999999999"], "argument id: expected an id from 1 to 2**63 - 1"),
    (["session", "--store", "/proc/self/x.db", "list"], "argument --store: cannot write /proc/self/x.db"),
    (["session", "--store", "s.db", "report", "--out", "/proc/self/r"], "argument --out: cannot write /proc/self/r"),
    (["panel", "--port", "99999", "--connect", NOWHERE], "argument --port: expected a TCP port from 0 to 65535, got '99999'"),
    (["motors", "simulate", "--port", "-1"], "argument --port: expected a TCP port from 0 to 65535, got '-1'"),
    (["daemon", "sim", "--duration", "0.1", "--summary-file", "/proc/self/x"], "argument --summary-file: cannot write /proc/self/x"),
    (["study", "synth", "x", "--study", "st", "--condition-s", "nan"], "argument --condition-s: expected a finite number > 0"),
    (["study", "synth", "x", "--study", "st", "--mass", "nan"], "argument --mass: expected a finite number > 20 and < 300"),
    (["study", "synth", "x", "--study", "st", "--condition-s", "0"], "argument --condition-s: expected a finite number > 0"),
    # their neighbours
    (["session", "--store", "s.db", "export", "99999999999999999999999"], "argument id: expected an id"),
    (["session", "--store", "s.db", "export", "1", "--out", "/proc/self/x.json"], "argument --out: cannot write /proc/self/x.json"),
    (["session", "--store", "s.db", "report", "--id", "99999999999999999999999"], "argument --id: expected an id"),
    (["session", "--store", "s.db", "run", "--wearer", "w", "--add-wearer", "--resume", "0", "--connect", NOWHERE], "argument --resume"),
    (["session", "--store", "/proc/self/x.db", "restore", "b.db"], "argument --store: cannot write"),
    (["wearer", "--store", "/proc/self/x.db", "list"], "argument --store: cannot write"),
    (["wearer", "--store", "s.db", "accept", "99999999999999999999999"], "argument session: expected an id"),
    (["protocol", "run", "--wearer", "w", "--store", "/proc/self/x.db", "--connect", NOWHERE], "argument --store: cannot write"),
    (["panel", "--port", "0", "--observer-port", "70000", "--connect", NOWHERE], "argument --observer-port: expected a TCP port"),
    (["panel", "--port", "0", "--stats-file", "/proc/self/x", "--connect", NOWHERE], "argument --stats-file: cannot write"),
    (["motors", "simulate", "--port", "65536"], "argument --port: expected a TCP port"),
    (["motors", "simulate", "--port", "0", "--speed", "nan"], "argument --speed: expected a finite number > 0"),
    (["motors", "zero", "--yes", "--settle", "-1"], "argument --settle: expected a finite number >= 0"),
    (["motors", "check", "--timeout", "nan"], "argument --timeout: expected a finite number > 0"),
    (["daemon", "sim", "--duration", "0.1", "--summary-file", "."], "argument --summary-file: cannot write .: it is a folder"),
    (["daemon", "sim", "--duration", "0.1", "--walk-file", "."], "argument --walk-file: cannot write .: it is a folder"),
    (["daemon", "sim", "--duration", "0.1", "--walk-file", "/proc/self/w.npz"], "argument --walk-file: cannot write /proc/self/w.npz"),
    (["daemon", "calibrate", "--record", "--speed", "1", "--timeout", "nan"], "argument --timeout: expected a finite number > 0"),
    (["demo", "--port", "99999", "--out", "d"], "argument --port: expected a TCP port"),
    (["demo", "--no-panel", "--out", "/proc/self/d"], "argument --out: cannot write /proc/self/d"),
    (["demo", "--no-panel", "--route-m", "nan", "--out", "d"], "argument --route-m: expected a finite number > 0"),
    (["demo", "--no-panel", "--votes", "-1", "--out", "d"], "protocol.votes: expected a value >= 1"),
    (["study", "synth", "x", "--study", "st", "--condition-s", "inf"], "argument --condition-s"),
    (["study", "synth", "x", "--study", "st", "--break-s", "nan"], "argument --break-s: expected a finite number >= 0"),
    (["study", "synth", "x", "--study", "st", "--steady-s", "nan"], "argument --steady-s: expected a finite number > 0"),
    (["study", "synth", "x", "--study", "st", "--speeds", "nan"], "argument --speeds: expected comma-separated finite numbers"),
    (["study", "synth", "x", "--study", "st", "--mass", "1e308"], "argument --mass"),
    (["study", "synth", "x", "--study", "/proc/self/st"], "argument --study: cannot write /proc/self/st"),
    (["study", "add", "x", "--study", "st", "--mass", "nan"], "argument --mass"),
    (["study", "add", "x", "--study", "st", "--mass", "70", "--steady-s", "-1"], "argument --steady-s"),
    (["study", "add", "x", "--study", "st", "--emg-scale", "0"], "argument --emg-scale: expected a finite number > 0"),
    (["study", "add", "x", "--study", "st", "--emg-fs", "nan"], "argument --emg-fs: expected a finite number > 0"),
    (["study", "add", "x", "--study", "st", "--emg-offset", "inf"], "argument --emg-offset"),
    (["study", "report", "x", "--study", "st", "--out", "/proc/self/r"], "argument --out: cannot write /proc/self/r"),
    (["recording", "run", "--out", "/proc/self/x.mcap", "--connect", NOWHERE], "argument --out: cannot write /proc/self/x.mcap"),
    (["recording", "run", "--out", "x.mcap", "--duration", "nan", "--connect", NOWHERE], "argument --duration: expected a finite number"),
    (["recording", "hr", "--replay", "p.txt", "--pace", "0", "--connect", NOWHERE], "argument --pace: expected a finite number > 0"),
    # a device id that is no key's part ('' or '#': a traceback from Zenoh; '*': every exo at once)
    (["status", "--device-id", "", "--connect", NOWHERE], "--device-id: a device id is 1 to 64 letters"),
    (["status", "--device-id", "exo$1", "--connect", NOWHERE], "--device-id: a device id is"),
    (["status", "--device-id", "*", "--connect", NOWHERE], "--device-id: a device id is"),
    (["panel", "--port", "0", "--device-id", "exo1/x", "--connect", NOWHERE], "--device-id: a device id is"),
    (["recording", "fetch", "--list", "--device-id", "**", "--connect", NOWHERE], "--device-id: a device id is"),
    # every other command that takes a device id: the one checked type (arguments.device_id)
    (["session", "--store", "s.db", "run", "--wearer", "w", "--device-id", "*", "--connect", NOWHERE], "--device-id: a device id is"),
    (["protocol", "run", "--wearer", "w", "--store", "s.db", "--device-id", "a/b", "--connect", NOWHERE], "--device-id: a device id is"),
    (["wearer", "--store", "s.db", "show", "w", "--device-id", "$", "--connect", NOWHERE], "--device-id: a device id is"),
    (["wearer", "--store", "s.db", "select", "w", "--device-id", "", "--connect", NOWHERE], "--device-id: a device id is"),
    (["wearer", "--store", "s.db", "accept", "1", "--device-id", "*", "--connect", NOWHERE], "--device-id: a device id is"),
    (["recording", "run", "--out", "x.mcap", "--device-id", "a/b", "--connect", NOWHERE], "--device-id: a device id is"),
    (["recording", "hr", "--device-id", "$", "--connect", NOWHERE], "--device-id: a device id is"),
    (["daemon", "run", "--device-id", "", "--connect", NOWHERE], "--device-id: a device id is"),
    (["daemon", "sim", "--duration", "0.1", "--device-id", "*"], "--device-id: a device id is"),
    (["daemon", "calibrate", "--record", "--speed", "1", "--device-id", "a/b"], "--device-id: a device id is"),
    (["daemon", "treadmill", "1.0", "--device-id", "$", "--connect", NOWHERE], "--device-id: a device id is"),
    (["assist", "on", "--device-id", "", "--connect", NOWHERE], "--device-id: a device id is"),
    (["bench", "net", "--device-id", "*"], "--device-id: a device id is"),
    # the remote-monitoring benchmarks: refused before minutes of measuring, not at the end
    (["bench", "remote", "--seconds", "nan"], "argument --seconds: expected a finite number > 0"),
    (["bench", "remote", "--estops", "-1"], "argument --estops: expected an integer >= 0"),
    (["bench", "remote", "--outage", "-5"], "argument --outage: expected a finite number >= 0"),
    (["bench", "remote", "--json", "/proc/self/r.json"], "argument --json: cannot write /proc/self/r.json"),
    (["bench", "fleet", "--json", "/proc/self/f.json"], "argument --json: cannot write /proc/self/f.json"),
]


@pytest.mark.parametrize("command", [["bench", "remote"], ["bench", "fleet"], ["recording", "fetch"], ["status"], ["router"]])
def test_the_remote_monitoring_commands_help(tmp_path, command):
    res = run_in(tmp_path, *command, "--help")
    assert res.returncode == 0 and "usage:" in res.stdout and "Traceback" not in res.stderr, res.stderr[-800:]


@pytest.mark.parametrize(("args", "words"), SLIPS, ids=[" ".join(a)[:60] for a, _ in SLIPS])
def test_a_slip_is_one_line_before_anything_runs(tmp_path, args, words):
    before = tree(tmp_path)
    res = run_in(tmp_path, *args, timeout=90)
    assert res.returncode == 2, (res.returncode, res.stdout[-800:], res.stderr[-2000:])
    assert "Traceback" not in res.stderr + res.stdout, res.stderr
    assert words in res.stderr, res.stderr
    errors = [line for line in res.stderr.splitlines() if "error" in line]
    assert len(errors) == 1, res.stderr  # argparse's usage lines, then the one error line
    assert tree(tmp_path) == before, "a refused command line changed files"


def test_a_panel_on_a_port_it_cannot_have_exits_instead_of_serving_on(tmp_path):
    res = run_in(tmp_path, "panel", "--port", "99999", "--observer-port", "-1", "--connect", NOWHERE, timeout=30)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr


def test_a_device_id_is_one_checked_type():
    assert arguments.device_id("exo-1_b") == "exo-1_b"
    for bad in ("*", "**", "a/b", "$", "", "exo 1", "exo1\x1b", "x" * 65):
        with pytest.raises(argparse.ArgumentTypeError, match="a device id is 1 to 64"):
            arguments.device_id(bad)


def test_what_the_shared_types_take():
    assert arguments.port("0") == 0 and arguments.port("65535") == 65535 and arguments.port_or_off("-1") == -1
    assert arguments.row_id(str(2**63 - 1)) == 2**63 - 1
    assert arguments.number(gt=0)("1e-9") == 1e-9 and arguments.numbers(gt=0)("0.6, 1,1.4") == (0.6, 1.0, 1.4)
    for bad in ("nan", "inf", "-inf", "0", "-1", "x", ""):
        with pytest.raises(argparse.ArgumentTypeError):
            arguments.number(gt=0)(bad)
    for bad in ("-1", "65536", "1.5", "0x10", ""):
        with pytest.raises(argparse.ArgumentTypeError):
            arguments.port(bad)
    for bad in ("0", "-1", str(2**63), "1.0"):
        with pytest.raises(argparse.ArgumentTypeError):
            arguments.row_id(bad)


@given(st.text(max_size=30))
def test_a_number_type_returns_a_finite_number_in_its_bounds_or_refuses(text):
    parse = arguments.number(gt=0, le=3600)
    try:
        v = parse(text)
    except argparse.ArgumentTypeError:
        return
    assert math.isfinite(v) and 0 < v <= 3600


@given(st.one_of(st.integers(), st.text(max_size=12)))
def test_a_port_type_returns_a_port_or_refuses(value):
    try:
        p = arguments.port(str(value))
    except argparse.ArgumentTypeError:
        return
    assert 0 <= p <= 65535


def test_output_paths_are_checked_where_they_would_be_written(tmp_path):
    (tmp_path / "file").write_text("")
    assert arguments.output_file(str(tmp_path / "new.json")) == tmp_path / "new.json"
    assert arguments.output_folder(str(tmp_path / "a" / "b")) == tmp_path / "a" / "b"  # made later, with its parents
    assert arguments.store_file(str(tmp_path / "runs" / "s.db")) == tmp_path / "runs" / "s.db"
    for parse, path in ((arguments.output_file, tmp_path), (arguments.output_file, tmp_path / "no" / "x"),
                        (arguments.output_folder, tmp_path / "file" / "x"), (arguments.store_file, tmp_path / "file" / "s.db"),
                        (arguments.output_folder, Path("/proc/self/x"))):  # fmt: skip
        with pytest.raises(argparse.ArgumentTypeError):
            parse(str(path))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # checking wrote nothing


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["assist", "off", "--wait", "nan", "--connect", NOWHERE], "argument --wait: expected a finite number > 0"),
        (["protocol", "run", "--wearer", "w", "--store", "s.db", "--every", "0", "--connect", NOWHERE], "argument --every"),
        (["daemon", "treadmill", "nan", "--connect", NOWHERE], "argument speed: expected a finite number > 0"),
        (["wearer", "--store", "s.db", "add", "kim", "--mass", "nan"], "--mass nan kg is not a body mass"),
        (["protocol", "run", "--wearer", "w", "--store", "s.db", "--connect", NOWHERE], "the session store s.db does not exist yet"),
    ],
)
def test_more_slips_are_refused_and_leave_no_store_behind(tmp_path, args, words):
    res = run_in(tmp_path, *args, timeout=60)
    assert res.returncode == 2 and words in res.stderr and "Traceback" not in res.stderr, res.stderr
    assert not (tmp_path / "s.db").exists(), "a refused command made a store"

"""Hostile and broken study files (issue 28): each refused by ``exo study add`` in one line naming the
file, the row or header field and what a body (or the format) allows, the study left as it was;
files of any size read in bounded memory; a wearer's name never leads out of the study folder.
Then the readers fuzzed: whatever bytes they are given, they return plausible values or refuse."""

from __future__ import annotations

import datetime as dt
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from exo_pbbo.study.edf import EdfError, EdfSignal, read_edf, write_edf
from exo_pbbo.study.emg import EMG_RATE_HZ, EMG_UV, load_emg
from exo_pbbo.study.heart_rate import read_payloads
from exo_pbbo.study.manifest import StudyManifest, load_manifest, save_manifest
from exo_pbbo.study.metabolic import VCO2, VO2, load_breaths
from exo_pbbo.study.tables import MAX_SPAN_S, WALL_RANGE, InputError

EXO = str(Path(sys.executable).with_name("exo"))
START = "2026-12-16T08:59:15+00:00"

# one worker runs this module, so its module fixture is made once
pytestmark = pytest.mark.xdist_group("study_inputs")


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A small synthetic study (one speed, 30 s conditions): its recording, metabolic CSV and EDF."""
    folder = tmp_path_factory.mktemp("base") / "study"
    res = subprocess.run([EXO, "study", "synth", "w", "--study", str(folder), "--speeds", "1", "--condition-s", "30", "--break-s", "10"],
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr
    return folder


def exo(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([EXO, *args], cwd=cwd, capture_output=True, text=True, timeout=120)


def refused(res: subprocess.CompletedProcess, words: str) -> None:
    assert res.returncode == 2, (res.returncode, res.stdout[-500:], res.stderr[-2000:])
    assert "Traceback" not in res.stderr and "Warning" not in res.stderr, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert words in res.stderr, res.stderr


def met_rows(text: str, edit) -> str:
    lines = text.splitlines()
    head, rows = lines[:6], [r.split(",") for r in lines[6:]]
    edit(rows)
    return "\n".join(head + [",".join(r) for r in rows]) + "\n"


def edf_field(raw: bytes, field: str, value: str, signal: int = 0, ns: int | None = None) -> bytes:
    b = bytearray(raw)
    ns = int(b[252:256]) if ns is None else ns
    at = {"records": (236, 8), "duration": (244, 8), "signals": (252, 4), "header": (184, 8)}
    if field in at:
        o, w = at[field]
    else:
        col = {"pmin": 104, "pmax": 112, "dmin": 120, "dmax": 128, "spr": 216}[field]
        o, w = 256 + col * ns + signal * 8, 8
    b[o : o + w] = value.encode().ljust(w)
    return bytes(b)


def sparse(path: Path, head: bytes, size: int) -> None:
    with open(path, "wb") as f:
        f.write(head)
        f.truncate(size)


def _set(rows, i, col, value):
    rows[i][col] = value


def _dup(rows, i):
    rows[i][0] = rows[i - 1][0]


METABOLIC = [
    ("a 10 MB line", lambda m: m + "x" * 10_000_000 + "\n", "line 88 is longer than 65536 characters"),
    ("a 10 MB cell", lambda m: met_rows(m, lambda r: _set(r, 5, 6, "9" * 10_000_000)), "line 12 is longer than 65536 characters"),
    ("a nan time", lambda m: met_rows(m, lambda r: _set(r, 3, 0, "nan")), "column 't', data row 4: 'nan' is not a time"),
    ("a negative time", lambda m: met_rows(m, lambda r: _set(r, 0, 0, "-5")), "data row 1: '-5' is before the file's start"),
    ("a repeated time", lambda m: met_rows(m, lambda r: _dup(r, 3)), "repeats the time of the row before at data row 4"),
    ("a time a day later", lambda m: met_rows(m, lambda r: _set(r, len(r) - 1, 0, "1e308")), "more than a day after the first row"),
    ("VO2 1e308", lambda m: met_rows(m, lambda r: _set(r, 4, 3, "1e308")), "data row 5: VO2 1e+308 mL/min is outside what a body gives"),
    ("VCO2 a million", lambda m: met_rows(m, lambda r: _set(r, 4, 4, "1000000")), "(VCO2 from 0 to 10000 mL/min)"),
    ("VO2 nan", lambda m: met_rows(m, lambda r: _set(r, 4, 3, "nan")), "column 'VO2', data row 5: 'nan' is not a finite number"),
    ("absolute times in year 9999",
     lambda m: "t,VO2,VCO2\n" + "".join(f"9999-12-31T23:59:{i:02d}+00:00,300,250\n" for i in range(40)), "is not a date of a recording"),
]  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize(("what", "make", "words"), METABOLIC, ids=[m[0] for m in METABOLIC])
def test_a_bad_metabolic_file_is_refused_at_add_naming_the_row(base, tmp_path, what, make, words):
    study = tmp_path / "study"
    shutil.copytree(base, study)
    yaml_before = (study / "study.yaml").read_bytes()
    (tmp_path / "m.csv").write_text(make((base / "w" / "metabolic.csv").read_text()))
    res = exo(tmp_path, "study", "add", "w", "--study", "study", "--recording", str(base / "w" / "recording.mcap"),
              "--metabolic", "m.csv", "--metabolic-start", START)  # fmt: skip
    refused(res, words)
    assert (study / "study.yaml").read_bytes() == yaml_before


@pytest.mark.slow
@pytest.mark.parametrize("start", ["9999-12-31T23:59:59+00:00", "1900-01-01T00:00:00+00:00"])
def test_a_start_no_recording_can_have_is_refused(base, tmp_path, start):
    res = exo(tmp_path, "study", "add", "w", "--study", str(base), "--recording", str(base / "w" / "recording.mcap"),
              "--metabolic", str(base / "w" / "metabolic.csv"), "--metabolic-start", start)  # fmt: skip
    refused(res, f"--metabolic-start: {start!r} is not a date of a recording (1985 to 2084)")


EDF = [
    ("records inf", lambda r: edf_field(r, "records", "inf"), "number of records is not a finite number ('inf')"),
    ("signals inf", lambda r: edf_field(r, "signals", "inf"), "number of signals is not a finite number"),
    ("header bytes inf", lambda r: edf_field(r, "header", "inf"), "number of header bytes is not a finite number"),
    ("samples per record 0", lambda r: edf_field(r, "spr", "0"), "samples per record of 'RF' must be a whole number from 1"),
    ("samples per record inf", lambda r: edf_field(r, "spr", "inf"), "samples per record of 'RF' is not a finite number"),
    ("record duration inf", lambda r: edf_field(r, "duration", "inf"), "record duration is not a finite number"),
    ("record duration 0", lambda r: edf_field(r, "duration", "0"), "record duration must be > 0 s"),
    ("record duration 1e-300", lambda r: edf_field(r, "duration", "1e-300"), "faster than any amplifier samples (100000 Hz at most)"),
    ("physical minimum nan", lambda r: edf_field(r, "pmin", "nan"), "physical minimum is not a finite number ('nan')"),
    ("physical maximum inf", lambda r: edf_field(r, "pmax", "inf"), "physical maximum is not a finite number ('inf')"),
    ("digital maximum 1e9", lambda r: edf_field(r, "dmax", "1e9"), "digital maximum must be a whole number from -32768 to 32767"),
]


@pytest.mark.slow
@pytest.mark.parametrize(("what", "make", "words"), EDF, ids=[e[0] for e in EDF])
def test_a_bad_edf_header_is_refused_at_add_naming_the_field(base, tmp_path, what, make, words):
    (tmp_path / "e.edf").write_bytes(make((base / "w" / "emg.edf").read_bytes()))
    yaml_before = (base / "study.yaml").read_bytes()
    res = exo(tmp_path, "study", "add", "w", "--study", str(base), "--recording", str(base / "w" / "recording.mcap"), "--emg", "e.edf")
    refused(res, words)
    assert res.stderr.startswith("error: EMG e.edf: "), res.stderr
    assert (base / "study.yaml").read_bytes() == yaml_before


EMG_CSV = [
    ("a value of 1e308 uV", "RF\n" + "1\n" * 1500 + "1e308\n" + "1\n" * 1500, [], "sample 1501: EMG RF 1e+308 uV is outside"),
    ("a 10 MB line", "RF,BF\n" + "1," * 5_000_000 + "1\n", [], "line 2 is longer than 65536 characters"),
    ("a tenth of a second", "RF\n" + "1\n" * 100, [], "100 samples at 1000 Hz is less than a second of EMG"),
    ("a start in year 9999", "RF\n" + "1\n" * 2000, ["--emg-start", "9999-01-01T00:00:00+00:00"], "is not a date of a recording"),
]


@pytest.mark.slow
@pytest.mark.parametrize(("what", "text", "extra", "words"), EMG_CSV, ids=[e[0] for e in EMG_CSV])
def test_a_bad_emg_csv_is_refused_at_add(base, tmp_path, what, text, extra, words):
    (tmp_path / "e.csv").write_text(text)
    yaml_before = (base / "study.yaml").read_bytes()
    res = exo(tmp_path, "study", "add", "w", "--study", str(base), "--recording", str(base / "w" / "recording.mcap"), "--emg", "e.csv",
              "--emg-fs", "1000", "--emg-start", START, *extra)  # fmt: skip
    refused(res, words)
    assert (base / "study.yaml").read_bytes() == yaml_before


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["metabolic", "emg-csv", "edf", "edf-records-unknown"])
def test_a_2_gb_sparse_file_is_refused_quickly_in_bounded_memory(base, tmp_path, kind):
    rec = str(base / "w" / "recording.mcap")
    head = (base / "w" / "emg.edf").read_bytes()[: 256 * 4]
    if kind == "metabolic":
        sparse(tmp_path / "f.csv", b"", 2 << 30)
        args, words = ["--metabolic", "f.csv", "--metabolic-start", START], "line 1 is longer than 65536 characters"
    elif kind == "emg-csv":
        sparse(tmp_path / "f.csv", b"", 2 << 30)
        args, words = ["--emg", "f.csv", "--emg-fs", "1000", "--emg-start", START], "line 1 is longer than 65536 characters"
    elif kind == "edf":
        sparse(tmp_path / "f.edf", head, 2 << 30)
        args, words = ["--emg", "f.edf"], "its header says 210: not one EDF file"
    else:
        sparse(tmp_path / "f.edf", edf_field(head, "records", "-1"), 2 << 30)
        args, words = ["--emg", "f.edf"], "is more than a day, more than a study reads"
    res = subprocess.run(["bash", "-c", 'ulimit -v 4000000; exec "$@"', "-", EXO, "study", "add", "w", "--study", str(base),
                          "--recording", rec, *args], cwd=tmp_path, capture_output=True, text=True, timeout=120)  # fmt: skip
    refused(res, words)


@pytest.mark.slow
@pytest.mark.parametrize("cmd", ["synth", "add", "report"])
def test_a_wearer_name_that_leaves_the_study_folder_is_refused(base, tmp_path, cmd):
    study = tmp_path / "inner" / "study"
    shutil.copytree(base, study)
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    extra = {"synth": ["--condition-s", "20", "--break-s", "5", "--speeds", "1"], "add": ["--mass", "70"], "report": []}[cmd]
    for name in ("../../outside", "/tmp/exo-outside", "..", ".hidden", "a/b"):
        res = exo(tmp_path, "study", cmd, name, "--study", str(study), *extra)
        assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
        assert "a name is one folder inside the study" in res.stderr, res.stderr
    assert sorted(str(p) for p in tmp_path.rglob("*")) == before and not Path("/tmp/exo-outside").exists()


def test_a_study_file_that_could_not_be_read_back_is_never_written(tmp_path):
    save_manifest(tmp_path, StudyManifest())
    before = (tmp_path / "study.yaml").read_bytes()
    from dataclasses import replace

    from exo_pbbo.study.manifest import WearerEntry

    for mass in (math.nan, 0.0, 1e308):
        with pytest.raises(InputError, match="left as it was"):
            save_manifest(tmp_path, replace(StudyManifest(), wearers={"w": WearerEntry(body_mass_kg=mass)}))
    assert (tmp_path / "study.yaml").read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["study.yaml"]
    (tmp_path / "study.yaml").write_text("wearers:\n  ../x:\n    body_mass_kg: 70\n")
    with pytest.raises(InputError, match="a name is one folder"):
        load_manifest(tmp_path)


# --- the readers, fuzzed ------------------------------------------------------------------
def _good_edf(tmp_path: Path) -> bytes:
    rng = np.random.default_rng(0)
    f = tmp_path / "good.edf"
    write_edf(f, dt.datetime(2026, 12, 16, 9), [EdfSignal("RF", "uV", 1000.0, rng.normal(0, 50, 3000)),
                                                 EdfSignal("FS", "V", 100.0, (np.arange(300) % 100 < 60) * 1.0)])  # fmt: skip
    return f.read_bytes()


FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
HEADER_FIELDS = ["records", "duration", "signals", "header", "pmin", "pmax", "dmin", "dmax", "spr"]
FIELD_TEXT = st.one_of(st.sampled_from(["inf", "-inf", "nan", "0", "-1", "1e-300", "1e300", "1.5", "", "-0", "99999999", "abc", "1e9"]),
                       st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=8))  # fmt: skip


def _plausible_emg(emg) -> None:
    assert EMG_RATE_HZ[0] <= emg.fs <= EMG_RATE_HZ[1] and emg.fs <= emg.n <= emg.fs * MAX_SPAN_S
    for x in emg.channels.values():
        assert np.all(np.isfinite(x)) and np.max(np.abs(x)) <= EMG_UV


@FUZZ
@given(edits=st.lists(st.tuples(st.sampled_from(HEADER_FIELDS), FIELD_TEXT, st.integers(0, 1)), min_size=1, max_size=4),
       cut=st.one_of(st.none(), st.integers(0, 20_000)), tail=st.binary(max_size=3000))  # fmt: skip
def test_edf_headers_and_sizes_fuzzed_give_plausible_emg_or_one_error(tmp_path, edits, cut, tail):
    raw = _good_edf(tmp_path)
    for fld, text, sig in edits:
        raw = edf_field(raw, fld, text, sig, ns=2)
    raw = (raw[:cut] if cut is not None else raw) + tail
    f = tmp_path / "f.edf"
    f.write_bytes(raw)
    try:
        e = read_edf(f)
    except EdfError as err:
        assert str(err).startswith(str(f)) and "\n" not in str(err)
    else:
        for s in e.signals:
            assert 0 < s.fs <= 100_000 and np.all(np.isfinite(s.data))
    try:
        _plausible_emg(load_emg(f, {"RF": "RF"}, "FS"))
    except InputError as err:
        assert "\n" not in str(err)


@FUZZ
@given(data=st.binary(max_size=4000))
def test_any_bytes_as_an_edf_file_give_one_error(tmp_path, data):
    f = tmp_path / "f.edf"
    f.write_bytes(b"0       " + data)
    with pytest.raises(InputError):
        _plausible_emg(load_emg(f))


CELL = st.one_of(st.sampled_from(["nan", "inf", "-1", "0", "1e308", "-1e308", "", "1,5", "0:00:01", "99:99:99", "x", '"', "\0",
                                  "2026-12-16T09:00:00Z", "9999-01-01T00:00:00Z"]),
                 st.floats(allow_nan=True, allow_infinity=True).map(str), st.text(max_size=6))  # fmt: skip


@FUZZ
@given(rows=st.lists(st.tuples(CELL, CELL, CELL), max_size=60), start=st.sampled_from([None, 1.8e9, 0.0]),
       junk=st.one_of(st.just(""), st.text(max_size=200)))  # fmt: skip
def test_metabolic_files_fuzzed_give_plausible_breaths_or_one_error(tmp_path, rows, start, junk):
    f = tmp_path / "m.csv"
    f.write_text(junk + "\nt,VO2,VCO2\n" + "".join(",".join(r) + "\n" for r in rows), encoding="utf-8", errors="replace")
    try:
        b = load_breaths(f, start_wall=start)
    except InputError as err:
        assert "\n" not in str(err)
        return
    assert len(b.vo2) >= 10 and np.all(np.diff(b.t_wall) > 0) and b.t_wall[-1] - b.t_wall[0] <= MAX_SPAN_S
    assert np.all((b.vo2 >= VO2.lo) & (b.vo2 <= VO2.hi)) and np.all((b.vco2 >= VCO2.lo) & (b.vco2 <= VCO2.hi))
    if start is None:
        assert np.all((b.t_wall >= WALL_RANGE[0]) & (b.t_wall < WALL_RANGE[1]))


@FUZZ
@given(data=st.binary(max_size=3000), header=st.sampled_from([b"", b"RF,BF\n", b"t,RF\n"]))
def test_any_bytes_as_an_emg_csv_give_plausible_emg_or_one_error(tmp_path, data, header):
    f = tmp_path / "e.csv"
    f.write_bytes(header + data)
    try:
        _plausible_emg(load_emg(f, None, None, 1.8e9, 1000.0, None, 1.0))
    except InputError as err:
        assert "\n" not in str(err)


@FUZZ
@given(lines=st.lists(st.tuples(CELL, st.one_of(st.binary(max_size=30).map(bytes.hex), st.text(max_size=8))), max_size=30),
       junk=st.binary(max_size=200))  # fmt: skip
def test_heart_rate_payload_files_fuzzed_give_ordered_payloads_or_one_error(tmp_path, lines, junk):
    f = tmp_path / "p.txt"
    f.write_bytes("".join(f"{t} {p}\n" for t, p in lines).encode("utf-8", "replace") + junk)
    try:
        got = read_payloads(f)
    except ValueError as err:
        assert "\n" not in str(err)
        return
    ts = [t for t, _ in got]
    assert all(math.isfinite(t) and 0 <= t <= 86_400 for t in ts) and ts == sorted(ts) and all(p for _, p in got)


@FUZZ
@given(text=st.one_of(st.text(max_size=400), st.binary(max_size=400).map(lambda b: b.decode("latin-1"))))
def test_study_files_fuzzed_load_or_give_one_error(tmp_path, text):
    (tmp_path / "study.yaml").write_bytes(text.encode("utf-8", "surrogatepass"))
    try:
        m = load_manifest(tmp_path)
    except InputError as err:
        assert "\n" not in str(err).strip() or "YAML" in str(err)
        return
    for name, w in m.wearers.items():
        assert "/" not in name and name not in (".", "..")
        assert w.body_mass_kg is None or 20 < w.body_mass_kg < 300


def test_the_fuzz_tests_see_real_files_accepted(tmp_path):
    """The fuzzed readers do accept good files: the tests above are not refusing everything."""
    f = tmp_path / "good.edf"
    f.write_bytes(_good_edf(tmp_path))
    e = load_emg(f, {"RF": "RF"}, "FS")
    _plausible_emg(e)
    assert e.fs == 1000.0 and e.footswitch is not None
    m = tmp_path / "m.csv"
    m.write_text("t,VO2,VCO2\n" + "".join(f"{3 * i},{900 + i},{800 + i}\n" for i in range(20)))
    assert len(load_breaths(m, start_wall=1.8e9).vo2) == 20


def test_an_edf_of_no_records_with_a_foot_switch_is_one_error(tmp_path):
    raw = edf_field(_good_edf(tmp_path), "records", "0", 0, ns=2)
    f = tmp_path / "empty.edf"
    f.write_bytes(raw[:768])  # the header only, saying 0 records
    with pytest.raises(InputError, match="holds no samples|less than a second"):
        _plausible_emg(load_emg(f, {"RF": "RF"}, "FS"))

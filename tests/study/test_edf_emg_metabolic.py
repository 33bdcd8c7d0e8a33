"""The outside devices' files: EDF (checked against edfio, an independent implementation),
EMG processing, and breath-by-breath metabolic exports with column maps."""

import datetime as dt

import numpy as np
import pytest

from exo_pbbo.study.edf import EdfError, EdfSignal, read_edf, write_edf
from exo_pbbo.study.emg import Emg, activation, band_pass, check_alignment, cycle_envelopes, heel_strikes, load_emg, windowed_rms
from exo_pbbo.study.metabolic import load_breaths, metabolic_power, steady_state
from exo_pbbo.study.tables import InputError

START = dt.datetime(2026, 12, 16, 9, 30, 5)


def test_our_edf_and_edfio_read_each_other(tmp_path):
    edfio = pytest.importorskip("edfio")
    rng = np.random.default_rng(0)
    x = rng.normal(0, 50, 4000)
    ours = tmp_path / "ours.edf"
    write_edf(ours, START, [EdfSignal("RF", "uV", 1000.0, x), EdfSignal("FS", "V", 1000.0, (np.arange(4000) % 1000 < 600) * 1.0)])
    theirs = edfio.read_edf(ours)
    assert [s.label for s in theirs.signals] == ["RF", "FS"]
    assert theirs.signals[0].sampling_frequency == 1000
    np.testing.assert_allclose(theirs.signals[0].data, x, atol=np.ptp(x) / 65535 + 1e-6)
    f = tmp_path / "theirs.edf"
    edfio.Edf([edfio.EdfSignal(x, 500, label="BF", physical_dimension="uV")], starttime=dt.time(9, 30, 5),
              recording=edfio.Recording(startdate=dt.date(2026, 12, 16))).write(f)  # fmt: skip
    back = read_edf(f)
    assert back.start == START and back.signals[0].label == "BF" and back.signals[0].fs == 500
    np.testing.assert_allclose(back.signals[0].data, x, atol=np.ptp(x) / 65535 * 2 + 1e-3)


def test_bad_edf_files_are_named(tmp_path):
    f = tmp_path / "x.edf"
    f.write_bytes(b"hello")
    with pytest.raises(EdfError, match="not an EDF file"):
        read_edf(f)
    good = tmp_path / "g.edf"
    write_edf(good, START, [EdfSignal("RF", "uV", 100.0, np.arange(500.0))])
    cut = tmp_path / "cut.edf"
    cut.write_bytes(good.read_bytes()[:-300])
    with pytest.raises(EdfError, match="cut off"):
        read_edf(cut)
    with pytest.raises(InputError, match=r"no signal for RF \('RECTUS'\)"):
        load_emg(good, {"RF": "RECTUS"})


def test_windowed_rms_band_pass_and_rectification():
    fs = 1000.0
    t = np.arange(0, 4, 1 / fs)
    sine = 100 * np.sin(2 * np.pi * 80 * t)
    assert np.median(windowed_rms(sine, fs)) == pytest.approx(100 / np.sqrt(2), rel=0.01)
    drift = 300 * np.sin(2 * np.pi * 1.5 * t)  # motion artefact: removed by the band-pass
    a = activation(sine + drift, fs)
    assert np.median(a[500:-500]) == pytest.approx(100 / np.sqrt(2), rel=0.03)
    assert np.std(band_pass(drift, fs)[500:-500]) < 1.0


def test_cycle_envelopes_put_a_burst_where_it_is_in_the_cycle():
    fs, T = 1000.0, 1.1
    t = np.arange(0, 60, 1 / fs)
    heel = np.arange(0.3, 60, T)
    phase = (np.interp(t, heel, 100 * np.arange(len(heel)), left=0, right=0)) % 100
    a = 10 + 50 * np.exp(-0.5 * ((phase - 60) / 5) ** 2)
    events = heel + 0.25 * T  # the exo's events at 25 % of the cycle
    env = cycle_envelopes(t, a, events, 25.0)
    assert len(env) >= 50
    assert abs(int(np.argmax(env.mean(axis=0))) - 60) <= 1
    hs = heel_strikes(((phase > 0) & (phase < 60)).astype(float), t)
    assert np.allclose(hs, heel[: len(hs)], atol=2e-3) and len(hs) >= len(heel) - 1


def test_the_foot_switch_finds_the_emg_clock_offset():
    fs, T, true_offset = 1000.0, 1.05, -0.137
    t_true = np.arange(0, 120, 1 / fs)
    heel = np.arange(0.5, 120, T) + np.random.default_rng(1).normal(0, 0.01, int(120 / T))
    phase = np.interp(t_true, heel, 100 * np.arange(len(heel))) % 100
    emg = Emg(t0_wall=1000.0 - true_offset, fs=fs, channels={"RF": np.zeros(len(t_true))}, footswitch=(phase < 60) * 1.0)
    events = heel + 0.25 * np.diff(np.append(heel, heel[-1] + T)) + 1000.0
    a = 10 + 50 * np.exp(-0.5 * ((phase - 60) / 5) ** 2)
    al = check_alignment(emg, a, events, 25.0, [("Assist On", 1000.0, 1120.0, True)])
    assert al.method == "foot switch" and al.offset_s == pytest.approx(true_offset, abs=0.005)


def test_metabolic_power_is_the_papers_equation():
    assert metabolic_power(1000.0, 850.0, 70.0) == pytest.approx((278 + 63.75) / 70)
    with pytest.raises(InputError, match="body mass"):
        metabolic_power(1000.0, 850.0, 0.0)
    t = np.arange(0.0, 300.0, 3.0)
    v = np.where(t < 120, 1.0, 2.0)
    s = steady_state(t, v, 300.0, 180.0)
    assert s.mean == pytest.approx(2.0) and s.n == 60


K5 = """COSMED K5 export
Subject,AB01
,
t,Rf,V'O2,V'CO2,HR
0:00:02.5,18,300,260,72
0:00:05.0,18,310,265,72
"""


def test_a_column_map_reads_another_export_and_wrong_columns_are_named(tmp_path):
    f = tmp_path / "k5.csv"
    body = "".join(f"0:{i // 60:02d}:{i % 60:04.1f},18,{1200 + i},{1000 + i},100\n" for i in range(10, 200, 3))
    f.write_text(K5 + body)
    b = load_breaths(f, {"vo2": "V'O2", "vco2": "V'CO2"}, start_wall=1000.0)
    assert b.t_wall[0] == 1002.5 and b.vo2[0] == 300 and len(b.vo2) == 2 + len(range(10, 200, 3))
    with pytest.raises(InputError, match=r"no column for vo2 \('VO2'\).*V'O2.*--metabolic-columns"):
        load_breaths(f, start_wall=1000.0)
    with pytest.raises(InputError, match="relative to its start"):
        load_breaths(f, {"vo2": "V'O2", "vco2": "V'CO2"})
    lpm = tmp_path / "lpm.csv"
    lpm.write_text("t,VO2,VCO2\n" + "".join(f"{i},1.2,1.0\n" for i in range(30)))
    with pytest.raises(InputError, match="L/min"):
        load_breaths(lpm, start_wall=0.0)
    assert load_breaths(lpm, start_wall=0.0, units="L/min").vo2[0] == 1200.0
    iso = tmp_path / "iso.csv"
    iso.write_text("t,VO2,VCO2\n" + "".join(f"2026-12-16T09:00:{i:02d}+00:00,1200,1000\n" for i in range(30)))
    assert load_breaths(iso).t_wall[0] == dt.datetime(2026, 12, 16, 9, tzinfo=dt.UTC).timestamp()

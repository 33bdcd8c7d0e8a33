"""A synthetic study from recording to report: the analysis recovers what was put in.

Tolerances (one speed, 5-min conditions, the last 3 min averaged, fixed seeds):
metabolic +-2.5 percentage points (8 % breath noise: ~60 breaths per window gives a 1 % SE
per mean, ~1.5 % for a difference), heart rate +-1 pp, EMG +-3 pp, the EMG clock offset
found by the foot switch within 25 ms of the truth (the exo's gait detector fires a few
ms after its nominal 25 % phase).
"""

import csv
import subprocess

import pytest

from exo_pbbo.study.analysis import analyse_wearer, reductions
from exo_pbbo.study.manifest import EmgSource, MetabolicSource, StudyManifest, StudySession, relative, save_manifest, with_session
from exo_pbbo.study.report import write_report
from exo_pbbo.study.synthetic import SyntheticWearer, generate
from tests.helpers import EXO
from tests.study.figure_checks import label_overlaps
from tests.study.markdown_tables import tables

TOL = {"met": 2.5, "hr": 1.0, "RF": 3.0, "BF": 3.0}

# one worker runs this module, so its module fixture is made once
pytestmark = pytest.mark.xdist_group("synthetic_study")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    folder = tmp_path_factory.mktemp("study")
    s = generate(folder / "SYN01", SyntheticWearer("SYN01", 72.0, seed=3), speeds=(1.0,), condition_s=300.0, break_s=60.0)
    met = MetabolicSource(file=relative(folder, s.metabolic), start=s.metabolic_start)
    sess = StudySession(recording=relative(folder, s.recording), metabolic=met,
                        emg=EmgSource(file=relative(folder, s.emg), columns={"RF": "RF", "BF": "BF"}, footswitch="FS"))  # fmt: skip
    save_manifest(folder, with_session(StudyManifest(), "SYN01", sess, 72.0))
    return folder, s, analyse_wearer(folder, "SYN01")


def _measure_name(measure: str) -> str | None:
    if measure.startswith("metabolic"):
        return "met"
    if measure.startswith("heart"):
        return "hr"
    if "mean A_t" in measure:
        return measure.split()[0]
    return None


@pytest.mark.slow
def test_the_analysis_recovers_the_reductions_put_in(study):
    _, s, wa = study
    truth = s.effects.expected_reductions()
    checked = 0
    for red in reductions(wa.results):
        name = _measure_name(red.measure)
        if name is None:
            continue
        want = truth[(name, red.condition, red.baseline)]
        assert red.pct == pytest.approx(want, abs=TOL[name]), (red.measure, red.condition, red.baseline, red.pct, want)
        checked += 1
    assert checked == 4 * 3  # 4 measures x (On vs No Exo, On vs Off, Off vs No Exo)


@pytest.mark.slow
def test_peak_and_integral_of_the_cycle_envelopes_follow_the_amplitude(study):
    _, s, wa = study
    by = {r.condition.name: r for r in wa.results}
    for m in ("RF", "BF"):
        on, off = by["Assist On"].emg[m], by["Assist Off"].emg[m]
        want = 100 * s.effects.emg_on_vs_off[m]
        assert 100 * (1 - on.peak / off.peak) == pytest.approx(want, abs=3.0)
        assert 100 * (1 - on.integral / off.integral) == pytest.approx(want, abs=3.0)
        assert on.events == "exo gait events" and by["No Exo"].emg[m].events == "foot switch"
        assert on.cycles > 100  # 3 min at ~1.1 s per cycle


@pytest.mark.slow
def test_the_last_three_minutes_are_steady_and_the_first_two_are_not(study):
    _, s, wa = study
    sess = wa.sessions[0]
    t, p = sess.power
    truth = s.wearer.metabolic_noexo(1.0) * s.effects.factor("met", "Assist On")
    c = next(c for c in sess.conditions if c.name == "Assist On")
    late = p[(t >= c.end - 180) & (t <= c.end)].mean()
    early = p[(t >= c.start) & (t < c.start + 120)].mean()
    assert late == pytest.approx(truth, rel=0.03)
    assert early < 0.93 * truth  # still rising (gas-exchange kinetics): why the paper averages the end


@pytest.mark.slow
def test_the_emg_alignment_is_checked_and_found(study):
    _, s, wa = study
    al = wa.sessions[0].alignment
    assert al.method == "foot switch"
    assert al.offset_s == pytest.approx(-s.emg_clock_error_s, abs=0.025)
    assert al.footswitch_matched[0] > 200 and len(al.period_checks) == 2
    assert all(abs(e / g - 1) < 0.01 for _, e, g in al.period_checks)
    assert not [w for w in wa.sessions[0].warnings if "EMG" in w]


@pytest.mark.slow
def test_the_report_writes_every_figure_from_the_recorded_data(study, tmp_path):
    _, _, wa = study
    files = write_report(wa, tmp_path / "report")
    names = {f.name for f in files}
    assert {"summary.md", "conditions.csv", "reductions.csv", "metabolic_heart_rate.png", "emg_activation.png", "emg_cycle.png",
            "mechanics_cycle.png", "timeline.png"} <= names  # fmt: skip
    text = (tmp_path / "report" / "summary.md").read_text()
    assert "Assist On" in text and "EMG clock offset applied" in text and "![emg_cycle](emg_cycle.png)" in text
    assert (
        len(tables(text)) == 3 and "## Exo mechanics" in text and text.count("Reduction = positive") == 1
    )  # valid Markdown; the sign convention said once
    with (tmp_path / "report" / "conditions.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert {r["wearer"] for r in rows} == {"SYN01"} and len(rows) == 3
    for f in files:
        if f.suffix == ".png":
            assert f.stat().st_size > 10_000


@pytest.mark.slow
def test_the_reduction_labels_of_a_wearers_bars_sit_above_every_bar_and_whisker(study):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from exo_pbbo.study.report import _bar_panel

    _, _, wa = study
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    assert _bar_panel(ax, wa, lambda r: r.metabolic, "metabolic rate (W/kg)", "metabolic rate")
    bad, checked = label_overlaps(fig)
    assert len(ax.texts) == 2 and not bad and checked > 10, bad
    plt.close(fig)


@pytest.mark.slow
def test_synth_add_report_as_processes_and_bad_input_in_one_line(tmp_path):
    study_dir = tmp_path / "st"

    def exo(*args, ok=True):
        res = subprocess.run([EXO, *args], capture_output=True, text=True, timeout=300)
        if ok:
            assert res.returncode == 0, res.stdout + res.stderr
        else:
            assert res.returncode == 2 and res.stderr.startswith("error: ") and len(res.stderr.strip().splitlines()) == 1, res.stderr
        return res

    synth = exo("study", "synth", "AB02", "--study", str(study_dir), "--speeds", "0.6", "--condition-s", "60", "--break-s", "10",
                "--steady-s", "36", "--emg-format", "csv")  # fmt: skip
    assert "synth [" in synth.stdout and "6/6 steps, done · EMG" in synth.stdout, synth.stdout  # progress: 3 walks, HR, cart, EMG
    rep = exo("study", "report", "AB02", "--study", str(study_dir))
    assert "Assist On vs Assist Off" in rep.stdout and (study_dir / "reports" / "AB02" / "summary.md").exists()
    assert "report [" in rep.stdout and "9/9 steps, done · summary.md" in rep.stdout, rep.stdout
    rec = study_dir / "AB02" / "recording.mcap"
    # the same files added by hand, with a column map
    exo("study", "add", "AB03", "--study", str(study_dir), "--recording", str(rec), "--mass", "60",
        "--emg", str(study_dir / "AB02" / "emg.csv"),
        "--emg-columns", "RF=RF", "--emg-fs", "1000", "--emg-start", "2026-12-16T08:59:30+00:00")  # fmt: skip
    exo("study", "report", "AB03", "--study", str(study_dir))
    # bad input: each named in one line
    r = exo("study", "add", "AB04", "--study", str(study_dir), "--recording", str(rec),
            "--metabolic", str(study_dir / "AB02" / "metabolic.csv"),
            "--metabolic-columns", "vo2=VO2_STPD", "--metabolic-start", "2026-12-16T08:59:15+00:00", ok=False)  # fmt: skip
    assert "VO2_STPD" in r.stderr and "--metabolic-columns" in r.stderr
    exo("study", "add", "AB05", "--study", str(study_dir), "--recording", str(rec))
    r = exo("study", "report", "AB05", "--study", str(study_dir), ok=False)
    assert "body mass is missing" in r.stderr
    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 8)
    r = exo("study", "add", "AB06", "--study", str(study_dir), "--recording", str(corrupt), "--mass", "70", ok=False)
    assert "corrupt.mcap" in r.stderr
    r = exo("study", "report", "NOBODY", "--study", str(study_dir), ok=False)
    assert "no wearer 'NOBODY'" in r.stderr
    (study_dir / "study.yaml").write_text((study_dir / "study.yaml").read_text().replace("steady_s:", "steady_secs:"))
    r = exo("study", "report", "AB02", "--study", str(study_dir), ok=False)
    assert "steady_secs" in r.stderr

"""Group statistics across wearers, the paper's group, the tables' Markdown and the group figure."""

import math
import subprocess

import numpy as np
import pytest
from scipy import stats

from exo_pbbo.study.analysis import disambiguate
from exo_pbbo.study.conditions import Condition
from exo_pbbo.study.group import group_stats, holm, mean_ci, paired_tests
from exo_pbbo.study.group_report import LABEL_BAND, group_figure, paper_table
from exo_pbbo.study.markdown import table
from exo_pbbo.study.synthetic import PAPER_METABOLIC, PAPER_SPEEDS, Effects, paper_group
from exo_pbbo.study.tidy import Row
from tests.helpers import EXO
from tests.study.figure_checks import label_overlaps
from tests.study.markdown_tables import tables


def test_holm_steps_down_and_keeps_the_order():
    # m = 3: 0.01 * 3, then max(0.03, 0.03 * 2), then max(0.06, 0.04 * 1)
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.5, math.nan, 0.01])[1] != holm([0.5, math.nan, 0.01])[1]  # nan stays nan
    assert holm([0.5, math.nan, 0.01])[0::2] == pytest.approx([0.5, 0.02])  # two tests counted, not three
    assert holm([0.6, 0.7]) == pytest.approx([1.0, 1.0])  # capped at 1


def test_paired_tests_are_scipys_and_a_reduction_is_positive():
    base = np.array([6.1, 5.4, 7.0, 6.6, 5.9, 6.3])
    on = base * np.array([0.84, 0.9, 0.83, 0.88, 0.86, 0.8])
    d_z, p_t, p_w = paired_tests(base, on)
    assert p_t == pytest.approx(stats.ttest_rel(base, on).pvalue)
    assert p_w == pytest.approx(stats.wilcoxon(base, on).pvalue)
    assert d_z == pytest.approx(np.mean(base - on) / np.std(base - on, ddof=1)) and d_z > 0
    g = group_stats([Row(f"S{i}", "s", c, 1.0, 1, "metabolic_rate", float(v), "W/kg")
                     for i in range(6) for c, v in (("No Exo", base[i]), ("Assist On", on[i]))])  # fmt: skip
    (c,) = g.comparisons
    assert c.mean_pct == pytest.approx(100 * np.mean(1 - on / base)) and c.mean_pct > 0
    assert c.ci_pct[0] < c.mean_pct < c.ci_pct[1]
    assert c.p_t_holm == pytest.approx(c.p_t)  # a family of one
    m, sd, ci = mean_ci(np.array([1.0, 2.0, 3.0]), 0.95)
    assert (m, sd) == (2.0, 1.0) and ci[1] - m == pytest.approx(stats.t.ppf(0.975, 2) / math.sqrt(3))


def test_undefined_tests_say_so_instead_of_raising():
    assert all(math.isnan(x) for x in paired_tests(np.array([5.0]), np.array([4.0])))
    d_z, p_t, p_w = paired_tests(np.array([5.0, 6.0, 7.0]), np.array([5.0, 6.0, 7.0]))  # no differences at all
    assert math.isnan(d_z) and math.isnan(p_t) and math.isnan(p_w)


def test_holm_runs_across_speeds_and_muscles_within_one_comparison():
    rows = []
    rng = np.random.default_rng(3)
    for i in range(8):
        for v in (0.6, 1.0):
            for mu in ("RF", "BF"):
                base = 40 + 5 * rng.standard_normal()
                for c, f in (("No Exo", 1.0), ("Assist Off", 1.05), ("Assist On", 0.8)):
                    rows.append(Row(f"S{i}", "s", c, v, 1, f"emg_rms_{mu}", base * f * (1 + 0.03 * rng.standard_normal()), "uV"))
    g = group_stats(rows)
    fam = [c for c in g.comparisons if c.condition == "Assist On" and c.baseline == "No Exo"]
    assert len(fam) == 4  # 2 speeds x 2 muscles
    assert sorted(c.p_t_holm for c in fam) == pytest.approx(holm(sorted(c.p_t for c in fam)))


def test_the_papers_group_reproduces_its_table():
    g = group_stats(paper_group())
    lines = paper_table(g, "metabolic_rate")
    (t,) = tables("\n" + "\n".join(lines) + "\n")
    head, rows = t[0], t[1:]
    assert head[:5] == ["speed", "n", "No Exo, mean ± SD", "Assist Off, mean ± SD", "Assist On, mean ± SD"]
    assert [r[0] for r in rows] == [f"{v:g} m/s" for v in PAPER_SPEEDS]
    for r, (no, on) in zip(rows, zip(PAPER_METABOLIC["No Exo"], PAPER_METABOLIC["Assist On"])):
        assert r[1] == "5"
        assert r[2] == f"{no[0]:.2f} ± {no[1]:.2f}" and r[4] == f"{on[0]:.2f} ± {on[1]:.2f}"
        assert "paired t-test p" in r[5] and "paired t-test p" in r[6]


@pytest.mark.slow
def test_every_table_of_the_group_report_is_valid_markdown_and_names_its_tests(tmp_path):
    res = subprocess.run([EXO, "study", "group", "--paper-group", "--out", str(tmp_path), "--study", str(tmp_path / "none")],
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stdout + res.stderr
    assert "5 wearers; reduction = positive" in res.stdout and "paired t-test p" in res.stdout
    files = list(tmp_path.iterdir())
    text = (tmp_path / "group.md").read_text()
    found = tables(text)
    assert len(found) >= 5
    assert text.count("reduction = positive") == 1  # the convention, said once
    for t in found:
        for row in t[1:]:
            for cell in row:
                if " p " in f" {cell} " or "p =" in cell or "p <" in cell:
                    assert "t-test" in cell or "Wilcoxon" in cell, cell
    assert {f.name for f in files} >= {"group.md", "long.csv", "wide.csv", "group_comparisons.csv", "group_metabolic_heart_rate.png"}


def test_the_checker_refuses_the_broken_tables_it_is_for():
    good = "\n".join(table(["a", "b"], [[1, "x|y"]]))
    assert tables("\n" + good + "\n") == [[["a", "b"], ["1", "x\\|y"]]]
    with pytest.raises(ValueError, match="header of 6 cells over a separator of 5"):
        tables("| a | b | c | d | e |  |\n|---|---|---|---|---|\n| 1 | 2 | 3 | 4 | 5 |\n")
    with pytest.raises(ValueError, match="3 cells under a header of 2"):
        tables("| a | b |\n|---|---|\n| 1 | 2 | 3 |\n")
    with pytest.raises(ValueError, match="separator"):
        tables("| a | b |\n| 1 | 2 |\n")
    with pytest.raises(ValueError, match="row of 1 cells"):
        table(["a", "b"], [[1]])


def test_a_condition_repeated_by_two_protocol_runs_is_numbered_and_warned():
    c = [Condition("No Exo", 1.0, 0.0, 10.0, label="1 of 3"), Condition("Assist On", 1.0, 20.0, 30.0, label="2 of 3"),
         Condition("No Exo", 1.0, 100.0, 110.0, label="1 of 3")]  # fmt: skip
    out, warns = disambiguate(c)
    assert [x.key for x in out] == ["No Exo @ 1 m/s (1 of 3, run 1)", "Assist On @ 1 m/s (2 of 3)", "No Exo @ 1 m/s (1 of 3, run 2)"]
    assert len(warns) == 1 and "No Exo @ 1 m/s (1 of 3) appears 2 times" in warns[0]
    assert disambiguate(out[1:2]) == (out[1:2], [])


def test_the_reduction_labels_sit_above_every_whisker_and_point():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = group_figure(group_stats(paper_group()), ["metabolic_rate", "heart_rate"], None)
    bad, checked = label_overlaps(fig)
    assert all(len(ax.texts) == 2 for ax in fig.axes)
    plt.close(fig)
    assert not bad and checked > 50 and 0 < LABEL_BAND < 0.3


def test_effects_are_set_by_name_and_a_wrong_name_is_refused():
    fx = Effects().with_values(on_vs_off=0.2, emg_on_vs_off_BF=0.0, hr_on_vs_off=0)
    assert fx.on_vs_off == 0.2 and fx.emg_on_vs_off == {"RF": 0.25, "BF": 0.0} and fx.hr_on_vs_off == 0.0
    assert fx.expected_reductions()[("BF", "Assist On", "Assist Off")] == pytest.approx(0.0)
    with pytest.raises(ValueError, match="'on_vs_of'"):
        Effects().with_values(on_vs_of=0.1)
    with pytest.raises(ValueError, match="no muscle 'XX'"):
        Effects().with_values(emg_on_vs_off_XX=0.1)


def test_mechanics_of_a_known_torque_and_motion():
    from exo_pbbo.study.mechanics import LegSamples, condition_mechanics

    t = 1000.0 + np.arange(0, 20, 0.005)
    w = 2 * np.pi  # one stride a second
    push = LegSamples(t, 2.0 * np.sin(w * t), np.sin(w * t), 2.0 * np.sin(w * t))  # torque with the motion: positive work
    brake = LegSamples(t, -2.0 * np.sin(w * t), np.sin(w * t), -2.0 * np.sin(w * t))  # against it: negative work
    events = {"left": 1000.25 + np.arange(20.0), "right": 1000.75 + np.arange(20.0)}
    m = condition_mechanics({"left": push}, events, (1002.0, 1018.0))
    assert m is not None and m.power_pos == pytest.approx(1.0, rel=0.01) and m.power_neg == pytest.approx(0.0, abs=1e-9)
    assert m.peak_torque == pytest.approx(2.0, rel=1e-3) and m.mean_torque == pytest.approx(4 / np.pi, rel=0.01)
    assert m.stride_time == pytest.approx(1.0) and m.cadence == pytest.approx(120.0)
    assert m.assist_share == pytest.approx(100 * (1 - 2 / np.pi * np.arcsin(0.25)), abs=1.5)  # 200 samples a stride
    both = condition_mechanics({"left": push, "right": brake}, events, (1002.0, 1018.0))
    assert both is not None and both.power_pos == pytest.approx(0.5, rel=0.01) and both.power_neg == pytest.approx(-0.5, rel=0.01)
    assert condition_mechanics({"left": push}, events, (2000.0, 2010.0)) is None  # no telemetry there: No Exo
    phase = (100.0 * (t - 1000.0)) % 100.0  # 0 % at each whole second
    m = condition_mechanics({"left": push}, events, (1002.0, 1018.0), phase=phase)
    assert m is not None and m.curves is not None
    x, tau, power = m.curves
    assert len(x) == 50 and tau[np.argmin(abs(x - 25))] == pytest.approx(2.0, abs=0.01)  # the torque's peak a quarter into the cycle
    assert np.nanmin(power) >= 0 and power[np.argmin(abs(x - 25))] == pytest.approx(2.0, abs=0.01)


@pytest.mark.parametrize(
    "line, key", [("ci_level: 1.5", "ci_level"), ("alpha: 0", "alpha"), ("assist_threshold_nm: -1", "assist_threshold_nm")]
)
def test_a_bad_group_setting_in_the_study_file_is_refused_naming_it(tmp_path, line, key):
    from exo_pbbo.study.manifest import load_manifest
    from exo_pbbo.study.tables import InputError

    (tmp_path / "study.yaml").write_text(line + "\n")
    with pytest.raises(InputError, match=key):
        load_manifest(tmp_path)


def test_two_protocol_runs_in_one_recording_are_two_trials_with_a_warning(tmp_path):
    from exo_pbbo.study.analysis import analyse_wearer
    from exo_pbbo.study.manifest import StudyManifest, StudySession, save_manifest, with_session
    from exo_pbbo.study.report import write_report
    from exo_pbbo.study.tidy import long_rows
    from exo_protocol import wire
    from exo_protocol.recording.recorder import Recorder

    t0, rec = 1.8e9, tmp_path / "AB01" / "day.mcap"
    rec.parent.mkdir()
    with Recorder(rec, threaded=False, fsync=False) as r:
        for run, start in ((1, 0.0), (2, 100.0)):  # the same protocol run twice: the same labels
            for k, (cond, bpm) in enumerate((("No Exo", 100 + run), ("Assist On", 95 + run))):
                a = t0 + start + 40.0 * k
                r.record(wire.ConditionMark(condition=cond, edge="start", t_wall=a, speed_mps=1.0, label=f"{k + 1} of 2"), a, a)
                for s in range(1, 30):
                    r.record(wire.HeartRate(bpm=bpm, t_wall=a + s, contact=True, sensor="test"), a + s, a + s)
                r.record(wire.ConditionMark(condition=cond, edge="end", t_wall=a + 30.0, speed_mps=1.0), a + 30.0, a + 30.0)
    save_manifest(tmp_path, with_session(StudyManifest(steady_s=20.0), "AB01", StudySession(recording="AB01/day.mcap"), 70.0))
    wa = analyse_wearer(tmp_path, "AB01")
    keys = [c.key for c in wa.sessions[0].conditions]
    assert keys == ["No Exo @ 1 m/s (1 of 2, run 1)", "Assist On @ 1 m/s (2 of 2, run 1)", "No Exo @ 1 m/s (1 of 2, run 2)",
                    "Assist On @ 1 m/s (2 of 2, run 2)"]  # fmt: skip
    assert sum("appears 2 times" in w for w in wa.sessions[0].warnings) == 2
    hr = [(x.condition, x.trial, x.value) for x in long_rows(wa) if x.outcome == "heart_rate"]
    assert hr == [("No Exo", 1, 101.0), ("Assist On", 1, 96.0), ("No Exo", 2, 102.0), ("Assist On", 2, 97.0)]
    write_report(wa, tmp_path / "report")
    text = (tmp_path / "report" / "summary.md").read_text()
    rows = [r[1] for r in tables(text)[0][1:]]
    assert len(rows) == len(set(rows)) == 4 and "appears 2 times" in text

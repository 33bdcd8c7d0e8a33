"""Known answers: ten synthetic wearers with effects put in (heart rate with none), made and
analysed by the commands a study team runs (``exo study synth --subjects``, ``exo study group``).

Short conditions keep it quick: one speed, 12 s per condition with the last 8 s averaged and
1 s kinetics (so the window is steady), the walker at 100 Hz. Each subject's effects differ
(SD 3 percentage points), so the group's true mean reduction is what was put in
(``Effects.expected_reductions``) and each 95 % CI should hold it; the fixed seed makes the
check repeatable.
"""

import csv
import subprocess

import pytest

from exo_pbbo.study.synthetic import Effects
from tests.helpers import EXO
from tests.study.markdown_tables import tables

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("group_known_answers")]

PUT_IN = {"hr_on_vs_off": 0.0, "hr_off_vs_noexo": 0.0}  # heart rate: no effect at all
NAMES = {"metabolic_rate": "met", "heart_rate": "hr", "emg_rms_RF": "RF", "emg_rms_BF": "BF"}


def _exo(*args: str, ok: bool = True) -> subprocess.CompletedProcess:
    res = subprocess.run([EXO, *args], capture_output=True, text=True, timeout=600)
    if ok:
        assert res.returncode == 0, res.stdout + res.stderr
    else:
        assert res.returncode == 2 and res.stderr.startswith("error: ") and len(res.stderr.strip().splitlines()) == 1, res.stderr
    return res


@pytest.fixture(scope="module")
def group(tmp_path_factory):
    study = tmp_path_factory.mktemp("group")
    effects = ",".join(f"{k}={v}" for k, v in PUT_IN.items())
    synth = _exo("study", "synth", "SYN", "--study", str(study), "--subjects", "10", "--speeds", "1.0", "--condition-s", "12",
                 "--break-s", "0", "--steady-s", "8", "--sim-hz", "100", "--tau-s", "1", "--seed", "7", "--effects", effects)  # fmt: skip
    assert "effects put in" in synth.stdout
    rep = _exo("study", "group", "--study", str(study))
    out = study / "reports" / "group"
    with (out / "group_comparisons.csv").open() as f:
        comps = list(csv.DictReader(f))
    return study, out, rep.stdout, comps


def test_each_effect_put_in_lies_in_its_95_percent_ci(group):
    _, _, _, comps = group
    truth = Effects().with_values(**PUT_IN).expected_reductions()
    checked = 0
    for c in comps:
        name = NAMES.get(c["outcome"])
        if name is None:
            continue
        want = truth[(name, c["condition"], c["baseline"])]
        lo, hi = float(c["reduction_pct_ci_low"]), float(c["reduction_pct_ci_high"])
        assert lo <= want <= hi, (c["outcome"], c["condition"], c["baseline"], lo, hi, want)
        assert int(c["n"]) == 10
        checked += 1
    assert checked == 4 * 3  # 4 outcomes x (On vs No Exo, On vs Off, Off vs No Exo)


def test_large_effects_are_significant_and_the_absent_one_is_not(group):
    _, _, _, comps = group
    truth = Effects().with_values(**PUT_IN).expected_reductions()
    large = absent = 0
    for c in comps:
        name = NAMES.get(c["outcome"])
        if name is None:
            continue
        want = truth[(name, c["condition"], c["baseline"])]
        if abs(want) >= 10:
            assert float(c["p_paired_t_holm"]) < 0.05 and float(c["p_wilcoxon_holm"]) < 0.05, c
            assert float(c["d_z"]) * want > 0  # d_z has the reduction's sign
            large += 1
        elif want == 0:
            assert float(c["p_paired_t"]) >= 0.05 and float(c["p_wilcoxon"]) >= 0.05, c
            absent += 1
    assert large >= 4 and absent == 3  # heart rate: On vs Off, On vs No Exo, Off vs No Exo


def test_the_exo_mechanics_are_described_per_worn_condition_and_not_tested(group):
    _, out, _, comps = group
    with (out / "group_descriptives.csv").open() as f:
        desc = {(d["outcome"], d["condition"]): d for d in csv.DictReader(f)}
    assert float(desc[("exo_peak_torque", "Assist On")]["mean"]) > 5 > 0.5 > float(desc[("exo_peak_torque", "Assist Off")]["mean"])
    assert 100 < float(desc[("cadence", "Assist On")]["mean"]) < 120  # steps/min at 1 m/s, about 1.1 s a stride
    assert ("exo_peak_torque", "No Exo") not in desc  # no exo, no telemetry
    assert not [c for c in comps if c["outcome"].startswith("exo_") or c["outcome"] in ("cadence", "stride_time")]
    assert "## Exo mechanics" in (out / "group.md").read_text()
    assert (out / "group_mechanics.png").stat().st_size > 10_000  # torque and power over the gait cycle


def test_the_tidy_tables_load_in_one_line(group):
    pq = pytest.importorskip("pyarrow.parquet")
    _, out, _, _ = group
    with (out / "long.csv").open() as f:
        long = list(csv.DictReader(f))
    assert list(long[0]) == ["wearer", "session", "condition", "speed_mps", "trial", "outcome", "value", "unit"]
    assert {r["wearer"] for r in long} == {f"SYN{i:02d}" for i in range(1, 11)}
    assert {r["unit"] for r in long if r["outcome"] == "metabolic_rate"} == {"W/kg"}
    table = pq.read_table(out / "long.parquet").to_pylist()
    assert len(table) == len(long) and table[0]["value"] == pytest.approx(float(long[0]["value"]))
    with (out / "wide.csv").open() as f:
        wide = list(csv.DictReader(f))
    assert len(wide) == 10 and "metabolic_rate__1__Assist_On" in wide[0]


def test_the_group_report_is_valid_markdown_and_the_command_says_the_convention(group):
    _, out, stdout, _ = group
    assert "10 wearers; reduction = positive" in stdout and "paired t-test p" in stdout
    text = (out / "group.md").read_text()
    assert len(tables(text)) >= 6
    assert (out / "group_metabolic_heart_rate.png").stat().st_size > 10_000 and (out / "group_emg.png").stat().st_size > 10_000


def test_bad_group_input_is_named_in_one_line(group, tmp_path):
    study = group[0]
    r = _exo("study", "group", "--study", str(study), "--wearers", "SYN01,NOBODY", ok=False)
    assert "no wearer 'NOBODY'" in r.stderr
    r = _exo("study", "group", "--study", str(tmp_path / "empty"), ok=False)
    assert "no wearers yet" in r.stderr
    r = _exo("study", "synth", "X", "--study", str(tmp_path / "s"), "--subjects", "2", "--effects", "on_vs_of=0.1", ok=False)
    assert "'on_vs_of'" in r.stderr and not (tmp_path / "s").exists()
    r = _exo("study", "synth", "A" * 99, "--study", str(tmp_path / "s"), "--subjects", "2", ok=False)  # A..A01: 101 characters
    assert "at most 100 characters" in r.stderr and not (tmp_path / "s").exists()

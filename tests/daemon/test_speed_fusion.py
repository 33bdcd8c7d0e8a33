"""The fused speed estimate: cycle features twice per cycle, the Kalman filter, the slope's
correction (the fused model's and the paper's), the consistency test, the calibration's fit
and the commands that use them."""

import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from exo_daemon.gait.cycle_detector import GaitDetector, cycle_from_speed
from exo_daemon.gait.fusion_calibration import HEADER, fit_fusion, read_rows, stride_rows
from exo_daemon.gait.slope import HipSlope, grade_from_mean, slope_corrected
from exo_daemon.gait.speed_calibration import CalibrationRefused, set_gait_keys
from exo_daemon.gait.speed_fusion import FusedSpeed, consistent, observed_speed
from exo_daemon.gait.stride_kinematics import StrideFeatures, StrideKinematics
from exo_daemon.settings import load_exo_config

EXO = str(Path(sys.executable).with_name("exo"))
G = load_exo_config().gait
DT = 0.001


def _thigh(v: float, t: np.ndarray, grade: float = 0.0, amp_noise: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A walker-like hip angle (rad) and velocity (rad/s) at steady speed ``v``."""
    ct = cycle_from_speed(v * (1 + 2.5 * grade if grade > 0 else 1 + 1.5 * -grade), G.speed_a, G.speed_b, G.speed_k)
    amp = (0.2 + 0.15 * v) * (1 + 1.5 * grade if grade > 0 else 1 - abs(grade))
    th = 2 * math.pi * t / ct
    q = 0.05 + 1.2 * grade + amp * (np.cos(th) + 0.15 * np.sin(2 * th))
    return q, np.gradient(q, t)


def test_kinematics_give_the_cycle_twice_per_cycle():
    t = np.arange(0, 12, DT)
    q, qd = _thigh(1.0, t)
    det, kin = GaitDetector(G, DT), StrideKinematics(G.hysteresis_rad, G.max_cycle_s)
    out = []
    for ti, qi, qdi in zip(t, q, qd):
        det.update(ti, qi)
        f = kin.update(ti, qi, qdi, det.reference)
        if f is not None:
            out.append((ti, f))
    late = [f for ti, f in out if ti > 6]  # the reference has settled
    ct = cycle_from_speed(1.0, G.speed_a, G.speed_b, G.speed_k)
    assert len(late) >= 8 and {f.at_event for f in late} == {True, False}
    assert all(abs(f.period_s - ct) < 0.01 for f in late)
    amp = 0.35
    assert all(abs(f.range_rad - (q.max() - q.min())) < 0.01 for f in late) and q.max() - q.min() > 2 * amp
    assert all(abs(f.mean_rad - 0.05) < 0.02 for f in late) and all(f.peak_flexion_velocity_rad_s > 1.0 for f in late)
    times = [ti for ti, _ in out if ti > 6]
    assert max(np.diff(times)) < 0.6 * ct  # an update every half cycle, not only at the event


def test_filter_follows_a_change_of_pace_and_ignores_an_outlier():
    fs = FusedSpeed(G)
    t = 0.0
    for _ in range(20):  # 1.0 m/s, four observations a stride
        t += 0.27
        fs.observe(t, 1.0)
    assert abs(fs.speed(t)[0] - 1.0) < 1e-6
    assert not fs.observe(t + 0.27, 2.0)  # 1 m/s off in a quarter stride: an outlier
    t += 0.27
    for _ in range(16):  # speeding up at 0.2 m/s^2 for 4.3 s
        t += 0.27
        fs.observe(t, 1.0 + 0.2 * (t - 5.67))
    v = fs.speed(t)[0]
    assert abs(v - (1.0 + 0.2 * (t - 5.67))) < 0.05
    fs.forget()
    assert fs.speed(t) == (None, None)


def test_slope_correction_and_consistency():
    g = replace(G, hip_flat_mean_rad=0.05, slope_mean_rad_per_grade=1.2, slope_speed_up=2.5, slope_speed_down=1.5)
    g = replace(g, fusion_bias_mps=0.0, fusion_cadence=1.0, fusion_range_mps_rad=0.0, fusion_swing_m_rad=0.0)  # the paper's model
    ct_up = cycle_from_speed(1.0 * (1 + 2.5 * 0.08), g.speed_a, g.speed_b, g.speed_k)  # 1 m/s at 8 %: the cadence of 1.2 m/s
    up = StrideFeatures(ct_up, 0.8, 1.8, 0.05 + 1.2 * 0.08, True)
    assert abs(grade_from_mean(up.mean_rad, 0.05, 1.2) - 0.08) < 1e-9
    assert abs(observed_speed(up, g) - observed_speed(up, replace(g, slope_correction=False)) / 1.2) < 1e-9
    assert abs(observed_speed(up, g) - 1.0) < 0.02
    # a stumble: a long cycle with a wide swing; cadence and range part ways
    ct = cycle_from_speed(1.0, g.speed_a, g.speed_b, g.speed_k)
    r = g.range_at_rest_rad + g.range_per_mps_rad * 1.0
    assert consistent(StrideFeatures(ct, r, 1.7, 0.05, True), g)
    assert not consistent(StrideFeatures(1.4 * ct, r + 0.3, 6.0, 0.05, True), g)
    assert consistent(StrideFeatures(1.4 * ct, r, 6.0, 0.05, True), replace(g, fusion_consistency_mps=0.0))


def test_slope_corrected_divides_by_the_over_reading():
    assert slope_corrected(1.2, 0.08, 2.5, 1.5) == pytest.approx(1.0)
    assert slope_corrected(1.09, -0.06, 2.5, 1.5) == pytest.approx(1.0)
    assert slope_corrected(1.0, 0.0, 2.5, 1.5) == 1.0
    assert slope_corrected(1.5, 0.9, 2.5, 1.5) == 1.0  # a divisor of 3.25 is kept at 1.5
    assert slope_corrected(1.0, -0.2, -5.0, -5.0) == 1.5  # a wild calibration: never more than half more
    assert slope_corrected(1.2, 0.08, math.nan, 1.5) == 1.2 and slope_corrected(1.2, math.inf, 2.5, 1.5) == 1.2
    assert grade_from_mean(0.05 + 1.2 * 0.5, 0.05, 1.2) == 0.25 and grade_from_mean(-1.0, 0.05, 1.2) == -0.25
    assert grade_from_mean(math.nan, 0.05, 1.2) == 0.0 and grade_from_mean(0.3, 0.05, 0.0) == 0.0


def _hip_slope(g, v: float, grade: float, seconds: float = 14.0, irregular: bool = False) -> HipSlope:
    """A :class:`HipSlope` fed ``seconds`` of both legs' thighs walked at ``v`` on ``grade``."""
    t = np.arange(0, seconds, DT)
    q, qd = _thigh(v, t, grade)
    ct = cycle_from_speed(v, g.speed_a, g.speed_b, g.speed_k)
    shift = int(round(ct / 2 / DT))  # the right leg half a cycle behind
    legs = {"left": (q, qd), "right": (np.roll(q, shift), np.roll(qd, shift))}
    det = {leg: GaitDetector(g, DT) for leg in legs}
    hs = HipSlope(g)
    for i, ti in enumerate(t):
        for leg, (ql, qdl) in legs.items():
            det[leg].update(ti, ql[i])
            hs.angle(leg, ti, ql[i], qdl[i], det[leg].reference, irregular)
    return hs


def test_hip_slope_reads_the_grade_and_corrects_the_papers_speed():
    g = replace(G, hip_flat_mean_rad=0.05, slope_mean_rad_per_grade=1.2, slope_cadence_up=2.5, slope_cadence_down=1.5)
    for grade in (0.06, -0.06, 0.0):
        hs = _hip_slope(g, 1.0, grade)
        assert len(hs.means) == g.slope_strides * 4
        assert hs.grade == pytest.approx(grade, abs=0.004), grade
        v_paper = 1.0 * (1 + 2.5 * grade if grade > 0 else 1 + 1.5 * -grade)  # what the cadence says
        assert hs.corrected(v_paper) == pytest.approx(1.0, abs=0.012), grade
    hs.forget()
    assert hs.grade == 0.0 and hs.corrected(1.1) == 1.1
    assert _hip_slope(g, 1.0, 0.06, irregular=True).grade == 0.0  # a curb's or a stumble's cycles are left out
    assert _hip_slope(replace(g, slope_mean_rad_per_grade=0.0), 1.0, 0.06).grade == 0.0  # slopes not seen


def _rows(seed: int) -> list:
    rng = np.random.default_rng(seed)
    rows = []
    for v, grade in [(0.6, 0), (0.8, 0), (1.0, 0), (1.2, 0), (1.4, 0), (1.0, 0.06), (1.0, -0.06)]:
        t = np.arange(0, 20, DT)
        q, qd = _thigh(v, t, grade)
        q = q + 0.003 * rng.standard_normal()
        rows += stride_rows(list(t), {"left": list(q)}, {"left": list(qd)}, G, v, grade)
    return rows


def test_calibration_fits_the_features_and_the_slope():
    rows = _rows(1)
    f = fit_fusion(rows, G.speed_a, G.speed_b, G.speed_k)
    assert f.rmse_mps < 0.02 and f.slope.n_slope > 0
    assert abs(f.slope.hip_flat_mean_rad - 0.05) < 0.01
    assert f.slope.mean_rad_per_grade is not None and abs(f.slope.mean_rad_per_grade - 1.2) < 0.1
    up_c, down_c = f.slope.cadence  # the thighs' cadence reads 2.5 (up) and 1.5 (down) fast per unit grade
    assert up_c is not None and down_c is not None and abs(up_c - 2.5) < 0.2 and abs(down_c - 1.5) < 0.2
    assert f.keys()["slope_cadence_up"] == up_c and f.keys()["slope_cadence_down"] == down_c
    g = replace(G, **f.keys())
    up = [r for r in rows if r[5] > 0][-1]
    assert abs(observed_speed(StrideFeatures(up[0], up[2], up[3], up[4], True), g) - 1.0) < 0.05
    with pytest.raises(CalibrationRefused, match="three or more speeds"):
        fit_fusion([r for r in rows if r[1] in (0.6, 0.8)], G.speed_a, G.speed_b, G.speed_k)
    with pytest.raises(CalibrationRefused, match="six columns"):
        read_rows("cycle_time_s,speed_mps\n1.1,1.0\n", "p.csv")
    text = set_gait_keys("gait:\n  fusion_cadence: 1.0   # wT\n  other: 3\n", {"fusion_cadence": 0.5, "slope_correction": False})
    assert "fusion_cadence: 0.5000 # wT" in text.replace("  #", " #") and "slope_correction: false" in text and "other: 3" in text


@pytest.mark.slow
def test_calibrate_fusion_command_fits_and_writes(tmp_path):
    import shutil

    pairs = tmp_path / "rows.csv"
    pairs.write_text(HEADER + "\n" + "".join(",".join(f"{x:.5f}" for x in r) + "\n" for r in _rows(2)))
    folder = tmp_path / "config"
    shutil.copytree(Path(__file__).resolve().parents[2] / "config", folder)
    res = subprocess.run(
        [EXO, "daemon", "calibrate", str(pairs), "--fusion", "--write", "--config", str(folder)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    assert "fused speed model from" in res.stdout and "per unit grade" in res.stdout
    cfg = load_exo_config(folder / "exo.yaml")
    assert abs(cfg.gait.hip_flat_mean_rad - 0.05) < 0.01 and cfg.gait.fusion_cadence != 1.0
    bad = tmp_path / "bad.csv"
    pairs_only = [(cycle_from_speed(v, G.speed_a, G.speed_b, G.speed_k) + dt, v) for v in (0.6, 1.0, 1.4) for dt in (-0.01, 0.01)]
    bad.write_text("cycle_time_s,speed_mps\n" + "".join(f"{t:.4f},{v}\n" for t, v in pairs_only))  # the speed model fits; no features
    before = (folder / "exo.yaml").read_text()
    res = subprocess.run(
        [EXO, "daemon", "calibrate", str(bad), "--fusion", "--write", "--config", str(folder)], capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 2 and "six columns" in res.stderr and "Traceback" not in res.stderr
    assert (folder / "exo.yaml").read_text() == before


@pytest.mark.slow
def test_plain_calibrate_of_a_recording_fits_the_slopes_figures_too(tmp_path):
    """The README's calibration (no --fusion) of six-column rows writes the speed model and the
    wearer's own mean hip angle and slope figures, which the default estimator's slope
    correction reads; a mean angle that does not move with the grade turns slopes off."""
    import shutil

    rows = _rows(3)
    folder = tmp_path / "config"
    shutil.copytree(Path(__file__).resolve().parents[2] / "config", folder)

    def calibrate(rs: list) -> subprocess.CompletedProcess[str]:
        pairs = tmp_path / "rows.csv"
        pairs.write_text(HEADER + "\n" + "".join(",".join(f"{x:.5f}" for x in r) + "\n" for r in rs))
        cmd = [EXO, "daemon", "calibrate", str(pairs), "--write", "--config", str(folder)]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=120)

    res = calibrate(rows)
    assert res.returncode == 0, res.stderr
    assert "the slope's figures" in res.stdout and "fused speed model" not in res.stdout
    g = load_exo_config(folder / "exo.yaml").gait
    assert abs(g.hip_flat_mean_rad - 0.05) < 0.01 and abs(g.slope_mean_rad_per_grade - 1.2) < 0.1
    assert abs(g.slope_cadence_up - 2.5) < 0.2 and abs(g.slope_cadence_down - 1.5) < 0.2
    assert g.fusion_cadence == G.fusion_cadence  # the fused model's weights only with --fusion
    level = [(*r[:4], 0.05 if r[5] else r[4], r[5]) for r in rows]  # the same angle on every grade
    res = calibrate(level)
    assert res.returncode == 0 and "too little to tell a slope" in res.stdout, res.stdout + res.stderr
    assert load_exo_config(folder / "exo.yaml").gait.slope_mean_rad_per_grade == 0.0
    before = (folder / "exo.yaml").read_text()
    wild = [(*r[:4], r[4] + 60 * r[5], r[5]) for r in rows]  # a grade given as % instead of rise / run
    res = calibrate(wild)
    assert res.returncode == 2 and "rad per unit grade, beyond the 5 a hip can" in res.stderr and "Traceback" not in res.stderr
    assert (folder / "exo.yaml").read_text() == before


def test_bad_fusion_settings_are_refused_naming_the_key(tmp_path):
    text = (Path(__file__).resolve().parents[2] / "config" / "exo.yaml").read_text()
    p = tmp_path / "exo.yaml"
    p.write_text(text.replace("speed_obs_sd_mps: 0.05", "speed_obs_sd_mps: -1"))
    from exo_protocol.config_loader import ConfigError

    with pytest.raises(ConfigError, match="gait.speed_obs_sd_mps"):
        load_exo_config(p)
    p.write_text(text.replace("speed_estimator: cadence", "speed_estimator: fuzzy"))
    with pytest.raises(ConfigError, match="gait.speed_estimator"):
        load_exo_config(p)

"""The control benchmark end to end, at a size that runs in seconds: it must keep printing what it claims."""

import json

import pytest

from exo_bench.control import main
from tests.helpers import EXO


@pytest.mark.slow
def test_bench_control_runs_and_reports_misses_by_cause(tmp_path, capsys):
    argv = ["--realtime-s", "1", "--floor-s", "0.5", "--windows", "1", "--treadmill-s", "14", "--route-m", "15", "--rt-priority", "0"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "misses by cause" in out and "floor misses by cause" in out and "stride fits' numpy part in a helper thread" in out
    report = json.loads((tmp_path / "bench_control.json").read_text())
    rt, floor = report["realtime"], report["floor"]
    # 1 s and the 0.2 s shutdown ramp at 1 kHz; a loaded machine skips deadlines, so few is allowed
    assert 200 <= rt["ticks"] <= 1300
    assert 0 <= rt["late_starts"] <= rt["deadline_misses"] <= rt["ticks"]
    assert 0 <= floor["late_starts"] <= floor["deadline_misses"] <= floor["ticks"]
    assert rt["can_frames_per_s"] > 3.0 * rt["ticks"] / rt["seconds"]  # two commands and two replies a tick
    # 14 s: assistance is whole after ~4 s (three recognized strides and a ramp), then 5 s to settle
    assert len(report["treadmill"]) == 3 and all(f["rmse_estimate_vs_desired_nm"] < 0.1 for f in report["treadmill"])


@pytest.mark.slow
def test_bench_control_runs_only_the_parts_asked_for_as_a_process(tmp_path):
    import subprocess

    cmd = [EXO, "bench", "control", "--parts", "route", "--route-m", "10", "--out", str(tmp_path)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "Outdoor route" in res.stdout and "Real time" not in res.stdout
    assert set(json.loads((tmp_path / "bench_control.json").read_text())) == {"route"}
    bad = subprocess.run([*cmd[:5], "--parts", "realtime,flight"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "unknown part 'flight'" in bad.stderr

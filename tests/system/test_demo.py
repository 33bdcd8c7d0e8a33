"""The README's main command, shortened: the whole product on the simulated exo."""

import json
import subprocess

import pytest

from tests.helpers import EXO


@pytest.mark.slow
def test_demo_quick_runs_everything_and_summarizes(tmp_path):
    out = tmp_path / "demo"
    res = subprocess.run(
        [EXO, "demo", "--quick", "--out", str(out), "--speeds", "0.6,1.4", "--port", "0"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr + res.stdout
    assert "panel:" in res.stdout and "SUMMARY" in res.stdout
    assert "VA at 0.6 m/s" in res.stdout and "VA at 1.4 m/s" in res.stdout
    assert "(one validation pair: VA can only be 0 or 1)" in res.stdout
    assert "[outdoor] [" in res.stdout and "40/40 m, done" in res.stdout, res.stdout[-3000:]  # a bar of the metres walked
    s = json.loads((out / "summary.json").read_text())
    assert set(s["speeds"]) == {"0.6", "1.4"}
    for r in s["speeds"].values():
        assert 0.0 <= r["va"] <= 1.0 and len(r["best"]) == 6
    rt = s["route"]
    assert 40 <= rt["walked_m"] < 41 and rt["rmse_true_vs_desired_nm"] < 0.3 and rt["rmse_speed_mps"] < 0.05 and not rt["faults"]
    # The optimized profiles reached the daemon's table, which the outdoor walk used.
    table = (out / "profiles.yaml").read_text()
    assert "speed_mps: 0.6" in table and "speed_mps: 1.4" in table
    assert (out / "summary.md").exists() and list(out.glob("session-*.png"))
    # The route's picture, drawn from the daemon's record of the walk beside the wearer's truth.
    from exo_daemon.simulation.walk_record import load_walk

    png = out / "route.png"
    assert str(png) in s["figures"] and "(route.png)" in (out / "summary.md").read_text()
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    walk = load_walk(out / "route-walk.npz")
    assert 39 < walk["distance"][-1] < 42 and 90 < len(walk["t"]) / walk["t"][-1] < 110  # about 100 samples/s
    assert abs(walk["speed"][-100:] - walk["speed_true"][-100:]).max() < 0.2 and abs(walk["td_l"]).max() > 1.0
    # The walks were recorded and the summary links the recording.
    from exo_protocol.recording.reader import read_topics

    marks, st = read_topics(out / "recording.mcap", {"/study/conditions", "/session/events", "/exo/gait_events"})
    assert st.complete and st.counts["/exo/telemetry/left"] > 100
    assert [m["condition"] for m in marks["/study/conditions"]].count("PbBO session") == 4  # start and end at 2 speeds
    assert {e["kind"] for e in marks["/session/events"]} >= {"applied", "vote", "done"} and marks["/exo/gait_events"]
    assert "(recording.mcap)" in (out / "summary.md").read_text() and s["recording"]["messages"] > 0

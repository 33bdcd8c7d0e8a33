"""Outdoor walks on the short ``test`` route: stops, starts, a stumble, a curb, standing and sitting."""

import math

import numpy as np
import pytest

from exo_bench.outdoor import ACTIVITY, figures, walk_route
from exo_daemon.cli import parser
from exo_daemon.gait.speed import StrideSpeed
from exo_daemon.gait.walking import PhaseSmoother, WalkingGate
from exo_daemon.settings import load_exo_config
from exo_daemon.simulation.outdoor_walk import ROUTES, RouteWalker, named_route

CFG = load_exo_config()
G = CFG.gait

# one worker runs this module, so its module fixture is made once
pytestmark = pytest.mark.xdist_group("outdoor_walks")


@pytest.fixture(scope="module")
def walk():
    cols, walker, dt = walk_route(CFG, "test", 7)
    return cols, walker, dt, figures(cols, walker, dt, 4, CFG.actuator.rate_limit_nm_s)


def test_routes_are_repeatable_by_seed():
    for name in ROUTES:
        assert named_route(name, 5) == named_route(name, 5)
        assert named_route(name, 5) != named_route(name, 6)

    def angles(seed):
        w = RouteWalker(named_route("test", seed), G, 0.01, seed)
        out = []
        for _ in range(40_000):  # 10 s at 0.25 ms
            w.advance(0.00025)
            out.append(w.thigh("left")[0])
        return np.array(out)

    a, b = angles(3), angles(3)
    assert np.array_equal(a, b) and not np.array_equal(a, angles(4))


@pytest.mark.slow
def test_the_walk_has_every_kind_of_moment(walk):
    _, walker, _, f = walk
    kinds = {k for _, k in walker.log}
    assert {"walk", "stop", "stand", "sit", "curb", "stumble"} <= kinds
    assert f["irregular_strides"] >= 2 and len(f["stops"]) >= 2 and len(f["resumes"]) >= 3


@pytest.mark.slow
def test_stop_brings_torque_to_zero_within_the_bound(walk):
    _, _, _, f = walk
    for stop in f["stops"]:
        assert stop["to_zero_s"] <= min(stop["last_stride_s"], G.stop_bound_s), stop


@pytest.mark.slow
def test_standing_and_sitting_never_assist(walk):
    cols, walker, _, f = walk
    assert f["not_walking_peak_nm"] == 0.0  # after the stop's bound, before the next start
    sitting = cols["activity"] == ACTIVITY["sit"]
    assert sitting.any() and np.all(cols["u_l"][sitting] == 0.0) and np.all(cols["u_r"][sitting] == 0.0)
    first_walk = next(t for t, k in walker.log if k == "walk")
    before = cols["t"] < first_walk + 1.0  # standing, then the first start's first second
    assert np.all(cols["share"][before] == 0.0)


@pytest.mark.slow
def test_start_resumes_after_recognized_strides_ramping_in(walk):
    cols, _, dt, f = walk
    for r in f["resumes"]:
        assert r["strides_to_any"] >= 2  # the first strides from standing are not assisted
        assert r["strides_to_full"] <= r["strides_to_any"] + 2
    share = cols["share"]
    rise = np.diff(share)
    # Ramped in over about one cycle time (>= 0.6 s): never more than dt / 0.6 s per tick.
    assert rise.max() <= dt / (G.resume_ramp_cycles * G.min_cycle_s) + 1e-9


@pytest.mark.slow
def test_stumble_and_curb_make_no_spike_or_step(walk):
    _, _, _, f = walk
    rise = CFG.actuator.rate_limit_nm_s * 1e-3
    # The limiter cuts at most one tick of a stumble's or curb's strides (with extension-positive
    # profiles one 0.6 Nm step after the stumble reaches its rise; with flexion none does).
    assert f["irregular_rate_limited_ticks"] <= 1
    assert f["irregular_max_step_nm"] <= rise + 1e-9
    assert f["irregular_max_desired_step_nm"] <= max(0.2, 1.5 * f["steady_max_desired_step_nm"])
    assert f["irregular_peak_nm"] <= CFG.actuator.peak_torque


def test_fidgets_and_weight_shifting_are_not_strides():
    gate = WalkingGate(G, 0.001)
    t = 0.0
    for _ in range(16):  # 20 s of small antiphase hip movements at 0.8 Hz, 0.1 rad range
        for _tick in range(1250):
            t += 0.001
            q = 0.05 * math.sin(2 * math.pi * 0.8 * t)
            gate.angle("left", q, 0.25)
            gate.angle("right", -q, 0.25)
            gate.update(t)
        gate.event("left", t)
        gate.event("right", t + 0.6)
    assert gate.recognized == 0 and gate.scale == 0.0 and gate.state == "standing"


def test_phase_smoother_takes_the_jump_out():
    ps = PhaseSmoother(0.25, 0.001)
    out = [ps.phase(0.0, 10.0, False, 1.0)]
    out.append(ps.phase(0.001, 25.0, True, 1.0))  # the event came 15 % early
    assert abs(out[-1] - 10.1) < 1e-9  # carried on, no jump
    for k in range(2, 400):
        out.append(ps.phase(k * 0.001, 25.0 + 0.1 * (k - 1), False, 1.0))
    steps = np.diff(out)
    assert steps.min() > 0 and steps.max() < 0.2  # forward, faster than 0.1 %/tick while catching up
    assert abs(out[-1] - (25.0 + 0.1 * 398)) < 1e-9  # caught up after a quarter cycle


def test_stride_speed_holds_a_stumble_and_follows_a_change():
    sp = StrideSpeed(G)
    for _ in range(6):
        sp.cycle(1.1)
    v0 = sp.speed()[0]
    sp.cycle(1.45)  # a stumble: both legs' cycles overlap it
    sp.cycle(1.42)
    assert sp.speed()[0] == v0
    sp.cycle(1.1)  # back: the held ones are dropped
    assert sp.speed()[0] == v0
    for _ in range(3):  # a real change: confirmed by three cycles
        sp.cycle(0.9)
    assert sp.speed()[0] > v0 + 0.2


@pytest.mark.slow
def test_the_loop_takes_a_slope_out_of_the_papers_speed():
    from exo_daemon.simulation.outdoor_walk import treadmill_route

    assert G.speed_estimator == "cadence" and G.slope_correction  # the shipped defaults
    cols, _, _ = walk_route(CFG, treadmill_route(1.0, 0.06, 25.0, seed=11), 11)
    steady = (cols["t"] > 12.0) & (cols["share"] >= 1.0) & (np.abs(cols["speed_true"] - 1.0) < 1e-9)  # past the grade's window
    late = steady & (cols["t"] < cols["t"][steady].max() - 3.0)  # not the last strides, where the walk ends
    assert late.sum() > 5000 and np.all(np.abs(cols["slope"][late] - 0.06) < 1e-9)
    # the cadence alone reads 1 + 2.365 x 0.06 = 1.14 m/s here (the calibration's over-reading)
    assert abs(float(np.mean(cols["speed"][late])) - 1.0) < 0.03


def test_route_argument():
    p = parser()
    assert p.parse_args(["sim", "--route"]).route == "800m"  # bare: the 800 m route as before
    assert p.parse_args(["sim", "--route", "park", "--seed", "3"]).route == "park"
    assert p.parse_args(["sim"]).route is None


@pytest.mark.slow
def test_the_walk_is_drawn_as_a_png(walk, tmp_path):
    from exo_pbbo.study.walk_plot import draw_walk

    cols, walker, _, _ = walk
    path = draw_walk(cols, walker.route.describe(), tmp_path / "walk.png")
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000  # three panels drawn, not an empty canvas


def test_hilltown_has_slopes_curbs_and_stops():
    r = named_route("hilltown", 4242)
    walks = [m for m in r.moments if type(m).__name__ == "Walk"]
    assert any(w.slope > 0.02 for w in walks) and any(w.slope < -0.02 for w in walks)
    kinds = {type(m).__name__ for m in r.moments}
    assert {"Curb", "Stand", "Stumble"} <= kinds and 500 < r.length_m < 1000


def test_bench_outdoor_refuses_an_unknown_route(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    exo = str(Path(sys.executable).with_name("exo"))
    res = subprocess.run(
        [exo, "bench", "outdoor", "--routes", "park,nowhere", "--out", str(tmp_path / "b")], capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 2 and "argument --routes: unknown route(s) nowhere" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "b").exists()


@pytest.mark.slow
def test_bench_outdoor_walks_the_demos_route_and_draws_it(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    exo = str(Path(sys.executable).with_name("exo"))
    out = tmp_path / "b"
    res = subprocess.run(
        [exo, "bench", "outdoor", "--routes", "demo", "--seeds", "3", "--set", "simulation.route_m=12", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    f = json.loads((out / "bench_outdoor.json").read_text())["routes"]["demo/3"]
    assert 12.0 <= f["walked_m"] < 17.0 and f["stops"] == [] and math.isfinite(f["track_true_assisted_nm"])
    assert 0.0 < f["speed_rmse_mps"] < 0.5 and "demo (seed 3, 12 m" in res.stdout
    assert (out / "bench_outdoor_demo_3.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_demos_walker_keeps_the_thigh_continuous_at_a_change_of_pace():
    from exo_daemon.simulation.walker import OutdoorRoute, Walker

    w = Walker(OutdoorRoute(40.0), G, 0.01, 3)  # 10 m at 1.0, 0.6, 1.4, 1.0 m/s
    q_prev, steps, speeds = w.thigh("left")[0], [], set()
    while w.distance < 40.0:
        w.advance(0.001)
        q = w.thigh("left")[0]
        steps.append(abs(q - q_prev))
        q_prev = q
        speeds.add(round(w.speed, 1))
    assert speeds >= {0.6, 1.0, 1.4}
    # the swing moves the thigh ~2.9 rad/s at 1.4 m/s (3 mrad a tick); a jump of 0.15 * 0.8 rad would be 40x that
    assert max(steps) < 0.005

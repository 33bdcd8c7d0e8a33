"""``exo bench panel`` as a person runs it: a process, its figures printed, its slips refused."""

import os
import re
import signal
import subprocess
import sys
import time

import pytest

from exo_bench.cpu_load import spin
from exo_bench.panel_browsers import descendants
from exo_bench.realtime_setup import other_cpus
from tests.helpers import EXO, communicate_or_stacks, wait_for
from tests.panel.conftest import CHROMIUM


def _bench(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    cmd = [EXO, "bench", "panel", "--chromium", CHROMIUM, "--rt-priority", "0", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_bench_panel_prints_rates_misses_and_the_control_window():
    # a small page: the bench holds the panel and both browsers to the laptop's cores (one here),
    # and a full-HD page alone can starve a renderer for seconds on a loaded machine
    res = _bench("--seconds", "3", "--rounds", "1", "--scene-hz", "10", "--viewport", "800x600")
    assert res.returncode == 0, res.stderr[-2000:]
    out = res.stdout
    rates = re.search(
        r"panel updates received per second \(slowest round\): browser 1 \(panel\) ([\d.]+), browser 2 \(observer\) ([\d.]+)", out
    )
    assert rates and all(float(r) > 1.0 for r in rates.groups()), out
    scene = re.search(r"3D scene updates received per second \(slowest round\): browser 1 ([\d.]+), browser 2 ([\d.]+)", out)
    assert scene and all(0.0 < float(r) <= 13.0 for r in scene.groups()), out  # --scene-hz 10 reached the panel, no faster
    misses = re.search(r"panel closed (\d+)/(\d+) .*open (\d+)/(\d+)", out)
    assert misses and int(misses[2]) > 300 and int(misses[4]) > 300, out  # ticks in each 3 s window (fewer on a loaded machine)
    control = re.search(r"control, no panel, the laptop's cores as busy \(([\d.]+) cores\): (\d+)/(\d+)", out)
    assert control and 0.05 < float(control[1]) and int(control[3]) > 300, out
    laptop = ",".join(str(c) for c in sorted(other_cpus()))
    held = rf"the panel and the browsers on the others, held by (a cpuset cgroup on CPU {laptop} |affinity only \(CPU {laptop};)"
    assert re.search(held, out), out
    assert "on the exo's CPU 0, most changed per s (closed / open / control): " in out, out


@pytest.mark.slow
def test_bench_panel_refuses_bad_rates_in_one_line():
    slips = ((["--scene-hz", "0"], "--scene-hz must be a finite number > 0"), (["--rounds", "0"], "--rounds >= 1"),
             (["--viewport", "big"], "--viewport must be WIDTHxHEIGHT"), (["--viewport", "100x100"], "320x240 to 7680x4320"),
             (["--plot-points", "1"], "--plot-points must be >= 2"))  # fmt: skip
    for args, words in slips:
        res = _bench(*args, timeout=60)
        assert res.returncode == 2 and words in res.stderr and "Traceback" not in res.stderr, res.stderr


def test_cpu_load_spins_its_share_and_refuses_others():
    c0 = time.process_time()
    assert spin(0.5, 0.4) >= 5  # 10 ms periods, fewer if this machine is busy
    half = time.process_time() - c0
    c0 = time.process_time()
    spin(0.0, 0.4)
    idle = time.process_time() - c0
    assert 0.05 < half <= 0.42 and idle < half / 2, (half, idle)  # CPU seconds: about 0.2 and about 0
    res = subprocess.run([sys.executable, "-m", "exo_bench.cpu_load", "--share", "1.5", "--seconds", "1"], capture_output=True, text=True)
    assert res.returncode == 2 and "--share must be 0 to 1" in res.stderr


def _alive(pid: int) -> bool:
    try:
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.slow
def test_bench_panel_stopped_by_sigterm_with_the_pages_open_leaves_nothing_running():
    # an open window long enough for a loaded machine to start Chromium in (both windows last --seconds)
    cmd = [EXO, "bench", "panel", "--chromium", CHROMIUM, "--rt-priority", "0", "--seconds", "20",
           "--rounds", "1"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    seen = []
    for line in proc.stderr:  # the bench says when the open window begins
        seen.append(line)
        if "panel + two browsers" in line:
            break
    # the panel, the browsers' driver and Chromium (with its own helpers), and a moment for the pages
    wait_for(lambda: len(descendants(proc.pid)) >= 4, 60, f"the panel and the browsers to run (after {seen})")
    time.sleep(2.0)
    children = set(descendants(proc.pid))
    proc.send_signal(signal.SIGTERM)
    out, err = communicate_or_stacks(proc, 60)
    assert proc.returncode == 130 and "exo bench panel: interrupted; no figures" in err and "Traceback" not in err, err[-3000:]
    assert "deadline misses" not in out
    wait_for(lambda: not [p for p in children if _alive(p)], 30, "nothing left running after the bench stopped")
    assert not os.path.exists(f"/sys/fs/cgroup/cpuset/exo-bench-laptop-{proc.pid}")  # the cpuset, if one was made, is gone

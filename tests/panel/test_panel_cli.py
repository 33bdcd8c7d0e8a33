"""``exo panel`` as a process: it serves, shows live telemetry, and ends cleanly on SIGTERM or SIGINT."""

import json
import os
import signal
import subprocess
import time
import urllib.request

import pytest

from tests.helpers import EXO, free_port, wait_for


@pytest.mark.slow
@pytest.mark.parametrize(("sig", "stream"), [(signal.SIGTERM, "auto"), (signal.SIGINT, "remote")])
def test_panel_process_serves_and_exits_cleanly_on_a_signal(daemon, endpoint, tmp_path, sig, stream):
    """Either stream: on loopback ``auto`` reads the full one; ``remote`` the 25 samples/s one."""
    port, stats = free_port(), tmp_path / "stats.json"
    proc = subprocess.Popen(
        [EXO, "panel", "--connect", endpoint, "--port", str(port), "--observer-port", "-1", "--stats-file", str(stats), "--stream", stream],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=os.environ | {"PYTHONUNBUFFERED": "1"},
    )
    try:
        line = ""
        while not line.startswith("panel:"):  # viser prints its own banner first
            line = proc.stdout.readline()
            assert line, f"exo panel ended before serving: {proc.stderr.read()}"
        assert f":{port}" in line
        assert f"telemetry: the {'full' if stream == 'auto' else stream} stream" in line
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read().lower()
        time.sleep(5.0)  # telemetry arrives and is pushed (to no browser: the count is the panel's)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "Traceback" not in err, err
    wait_for(stats.exists, 10.0, "the stats file written on the way out")
    assert json.loads(stats.read_text())["updates"] > 0  # it was showing the daemon's telemetry

"""The daemon's systemd unit: verified offline by systemd-analyze (any warning fails)."""

import os
import subprocess
import sys
from pathlib import Path

from exo_daemon.systemd_notify import HealthWatchdog, sd_notify
from tests.helpers import needs

UNIT = Path(__file__).resolve().parents[2] / "systemd" / "exo-daemon.service"


def test_unit_has_the_safety_relevant_settings():
    text = UNIT.read_text()
    must = ("Type=notify", "WatchdogSec=", "Restart=on-failure", "AF_CAN", "ExecStartPre=+/sbin/ip link set can0 up", "KillSignal=SIGTERM")
    for line in must:
        assert line in text


@needs("systemd-analyze")
def test_systemd_analyze_verify_is_clean(tmp_path):
    exo = Path(sys.executable).with_name("exo")
    unit = tmp_path / UNIT.name
    unit.write_text(UNIT.read_text().replace("/opt/exo-pbbo/.venv/bin/exo", str(exo)))
    res = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True)
    assert res.returncode == 0 and not res.stderr.strip(), res.stderr


def test_watchdog_pings_only_while_the_loop_ticks():
    ticks = [0]
    pings = []
    wd = HealthWatchdog(lambda: ticks[0], interval_s=0.1, notify=pings.append).start()
    try:
        import time

        for _ in range(10):  # a healthy loop
            ticks[0] += 1
            time.sleep(0.02)
        time.sleep(0.1)
        healthy = len(pings)
        time.sleep(0.4)  # the loop is stuck: no more pings
        assert healthy >= 2 and len(pings) == healthy
    finally:
        wd.stop()


def test_sd_notify_reaches_the_socket(tmp_path):
    import socket

    path = tmp_path / "notify.sock"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as srv:
        srv.bind(str(path))
        old = os.environ.get("NOTIFY_SOCKET")
        os.environ["NOTIFY_SOCKET"] = str(path)
        try:
            assert sd_notify("READY=1")
        finally:
            if old is None:
                del os.environ["NOTIFY_SOCKET"]
            else:
                os.environ["NOTIFY_SOCKET"] = old
        assert srv.recv(100) == b"READY=1"
    assert not sd_notify("READY=1") or os.environ.get("NOTIFY_SOCKET")

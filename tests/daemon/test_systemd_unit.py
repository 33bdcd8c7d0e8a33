"""The daemon's systemd unit: verified offline by systemd-analyze (any warning fails)."""

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from exo_daemon.systemd_notify import HealthWatchdog, sd_notify
from tests.helpers import EXO, free_port, needs, wait_for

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

        for _ in range(20):  # a healthy loop
            ticks[0] += 1
            time.sleep(0.02)
        # a ping for the ticks (the check after the last tick may come late on a loaded machine)
        wait_for(lambda: pings, 10, "a ping for a loop that ticked")
        time.sleep(0.5)  # the loop is stuck
        healthy = len(pings)
        time.sleep(0.5)  # no more pings
        assert len(pings) == healthy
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


@pytest.mark.slow
def test_a_notify_socket_that_cannot_be_reached_is_said_once_and_the_daemon_still_stops_cleanly(tmp_path):
    """A NOTIFY_SOCKET that is gone must not make the daemon fail half-way through its
    shutdown, leaving its Zenoh session open and the process deaf to SIGTERM."""
    env = os.environ | {"NOTIFY_SOCKET": str(tmp_path / "gone" / "notify.sock"), "WATCHDOG_USEC": "2000000", "PYTHONUNBUFFERED": "1"}
    cmd = [EXO, "daemon", "sim", "--network", "--listen", f"tcp/127.0.0.1:{free_port()}", "--duration", "0", "--pace", "1"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=tmp_path)
    lines: list[str] = []

    def read() -> None:
        assert p.stdout is not None
        lines.extend(line.rstrip() for line in p.stdout)

    threading.Thread(target=read, daemon=True).start()
    try:
        wait_for(lambda: any(ln.startswith("exo daemon:") for ln in lines), 60, "the daemon to start")
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=30) == 0, "\n".join(lines)
    finally:
        if p.poll() is None:
            p.kill()
    text = "\n".join(lines)
    assert "shutdown complete" in text and "Traceback" not in text, text
    assert text.count("not sent to NOTIFY_SOCKET") == 2, text  # READY and STOPPING, each said once

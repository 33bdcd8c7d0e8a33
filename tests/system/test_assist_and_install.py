"""`exo assist` against a running daemon, and `exo install` into a temporary root, as processes."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.helpers import free_port, wait_for

EXO = str(Path(sys.executable).with_name("exo"))


def assist(op: str, endpoint: str) -> subprocess.CompletedProcess:
    return subprocess.run([EXO, "assist", op, "--connect", endpoint, "--wait", "30"], capture_output=True, text=True, timeout=90)


@pytest.mark.slow
def test_assistance_comes_back_after_an_estop_and_a_reset(daemon, endpoint):
    sup = daemon.dm.loop.supervisor
    sup.estop("test e-stop")
    wait_for(lambda: sup.state.value == "fault", what="the e-stop fault")
    refused = assist("on", endpoint)
    assert refused.returncode == 1 and "reset first" in refused.stderr and "test e-stop" in refused.stderr
    assert assist("reset", endpoint).returncode == 0
    wait_for(lambda: sup.state.value == "off", what="off after the reset")
    res = assist("on", endpoint)
    assert res.returncode == 0, res.stderr
    wait_for(lambda: sup.state.value == "assist" and daemon.dm.profile.mode == "table", what="assisting again")
    assert assist("off", endpoint).returncode == 0
    wait_for(lambda: sup.state.value == "off" and daemon.dm.profile.mode == "off", what="assistance off")


def test_assist_without_a_daemon_says_so_quickly():
    res = assist("on", f"tcp/127.0.0.1:{free_port()}")
    assert res.returncode == 3 and "nothing answers at" in res.stderr and "Traceback" not in res.stderr
    res = assist("on", "bogus://x")
    assert res.returncode == 3 and "'bogus://x' is not an endpoint" in res.stderr


@pytest.mark.skipif(os.geteuid() != 0, reason="installing creates a system user: root only")
def test_install_into_a_temporary_root(tmp_path):
    root = tmp_path / "root"
    (root / "etc").mkdir(parents=True)
    for name in ("passwd", "group", "shadow", "gshadow"):
        (root / "etc" / name).write_text("")
    res = subprocess.run([EXO, "install", "--root", str(root)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert any(line.startswith("exo:") for line in (root / "etc" / "passwd").read_text().splitlines())
    assert any(line.startswith("exo:") for line in (root / "etc" / "group").read_text().splitlines())
    folder = root / "etc" / "exo-pbbo"
    assert yaml.safe_load((folder / "exo.yaml").read_text())["device_id"] == "exo1"
    assert (folder / "profiles.yaml").exists() and folder.stat().st_mode & 0o070 == 0o070  # the daemon's group writes here
    unit = (root / "etc" / "systemd" / "system" / "exo-daemon.service").read_text()
    assert f"ExecStart={EXO} daemon run" in unit and "Environment=EXO_CONFIG_DIR=/etc/exo-pbbo" in unit
    edited = (folder / "exo.yaml").read_text().replace("device_id: exo1", "device_id: mine").replace("backend: simulated", "backend: can")
    (folder / "exo.yaml").write_text(edited)
    again = subprocess.run([EXO, "install", "--root", str(root)], capture_output=True, text=True, timeout=60)
    assert again.returncode == 0 and "user exo: present" in again.stdout and "kept" in again.stdout
    assert (folder / "exo.yaml").read_text() == edited  # an edited config survives a reinstall
    check = subprocess.run([EXO, "check-config", "--config", str(folder)], capture_output=True, text=True, timeout=60)
    assert check.returncode == 0, check.stderr


def test_install_refuses_a_folder_that_is_not_a_system_root(tmp_path):
    res = subprocess.run([EXO, "install", "--root", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "has no etc/ folder" in res.stderr

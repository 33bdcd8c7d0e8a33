"""Motor backends by name (``motors.backend``): the daemon on ``can`` carries no simulation, the
simulated exo's truth arrives as the backend's annotator, and a backend the config names wrongly,
or not at all, is refused with the key named.

The daemon runs as the unit starts it (``exo daemon run``, the unit's environment), inside a
small harness that writes the process's ``sys.modules`` when the command returns, so the
modules it imported over its whole life are seen: start, the loop and the Zenoh node, shutdown.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from exo_daemon.settings import load_exo_config
from exo_protocol import wire
from exo_protocol.config_loader import ConfigError
from tests.daemon.test_deployed_daemon import Motors, NotifySocket, Watch, config_folder, watchdog_usec
from tests.helpers import EXO, free_port, wait_for

ROOT = Path(__file__).resolve().parents[2]

HARNESS = """
import json, sys
out = sys.argv[1]
sys.argv = ["exo", *sys.argv[2:]]
from exo_protocol.cli import entry
try:
    code = entry()
finally:
    with open(out, "w") as f:
        json.dump(sorted(sys.modules), f)
sys.exit(code)
"""

TRUTH = ("tau_true_l", "tau_true_r", "speed_true")


def run_daemon(folder: Path, notify: NotifySocket, modules: Path) -> subprocess.Popen:
    """``exo daemon run`` with the unit's environment, its modules written to ``modules`` at exit."""
    unit_env = {"NOTIFY_SOCKET": str(notify.path), "WATCHDOG_USEC": watchdog_usec(ROOT / "systemd" / "exo-daemon.service")}
    env = os.environ | {"EXO_CONFIG_DIR": str(folder)} | unit_env
    cmd = [sys.executable, "-c", HARNESS, str(modules), "daemon", "run"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env | {"PYTHONUNBUFFERED": "1"})


class TelemetryTruth(Watch):
    """A laptop-side watch that also keeps the truth columns of every telemetry row."""

    def __init__(self, endpoint: str) -> None:
        self.truth: list[tuple] = []
        super().__init__(endpoint)

    def _on_telemetry(self, sample) -> None:
        super()._on_telemetry(sample)
        msg = wire.decode_as(sample.payload.to_bytes(), wire.Telemetry)
        idx = [msg.columns.index(c) for c in TRUTH]
        self.truth += [tuple(r[i] for i in idx) for r in msg.rows]


def stop(daemon: subprocess.Popen) -> tuple[str, str]:
    daemon.send_signal(signal.SIGTERM)
    out, err = daemon.communicate(timeout=30)
    assert daemon.returncode == 0, err[-3000:]
    assert "shutdown complete" in out
    return out, err


def test_the_daemon_on_the_can_backend_never_imports_the_simulation(tmp_path):
    can_port, zenoh_port = free_port(), free_port()
    folder = config_folder(tmp_path, can_port, zenoh_port, source=ROOT / "config")
    endpoint = f"tcp/127.0.0.1:{zenoh_port}"
    motors = Motors(folder, can_port, exo_command=Path(EXO))
    notify = NotifySocket(tmp_path / "notify.sock")
    modules = tmp_path / "modules.json"
    daemon = run_daemon(folder, notify, modules)
    watch = None
    try:
        wait_for(lambda: notify.times("READY=1"), 30, "READY=1")
        watch = TelemetryTruth(endpoint)
        wait_for(lambda: len(watch.truth) > 50, 20, "telemetry: the loop ticking on the motors' replies")
        out, _ = stop(daemon)
        wait_for(lambda: motors.disconnects(), 10, "the motors to see the daemon go")
    finally:
        if watch is not None:
            watch.close()
        if daemon.poll() is None:
            daemon.kill()
        notify.close()
        motors.close()
    assert f"socketcand can0 at 127.0.0.1:{can_port}" in out
    loaded = json.loads(modules.read_text())
    assert "exo_daemon.motors.backend" in loaded and "exo_daemon.control.loop" in loaded and "exo_daemon.network.node" in loaded
    assert [m for m in loaded if m.startswith("exo_daemon.simulation")] == []
    # the hardware path has no truth to tell: the columns are there, empty
    assert watch.truth and set(watch.truth) == {(None, None, None)}
    last = motors.disconnects()[-1]  # the motors were driven, and left out of motor mode
    assert min(last["commands"].values()) > 100 and last["mode"] == {"1": "exit", "2": "exit"}, last


def test_the_simulated_backend_is_loaded_by_its_name_and_brings_its_truth(tmp_path):
    zenoh_port = free_port()
    folder = tmp_path / "config"
    shutil.copytree(ROOT / "config", folder)
    exo = yaml.safe_load((folder / "exo.yaml").read_text())
    assert exo["motors"]["backend"] == "simulated"  # the shipped default
    exo["network"] |= {"listen": [f"tcp/127.0.0.1:{zenoh_port}"]}
    (folder / "exo.yaml").write_text(yaml.safe_dump(exo, sort_keys=False))
    notify = NotifySocket(tmp_path / "notify.sock")
    modules = tmp_path / "modules.json"
    daemon = run_daemon(folder, notify, modules)
    watch = None
    try:
        wait_for(lambda: notify.times("READY=1"), 30, "READY=1")
        watch = TelemetryTruth(f"tcp/127.0.0.1:{zenoh_port}")
        wait_for(lambda: len(watch.truth) > 50, 20, "telemetry")
        out, _ = stop(daemon)
    finally:
        if watch is not None:
            watch.close()
        if daemon.poll() is None:
            daemon.kill()
        notify.close()
    assert "simulated exo, treadmill at 1 m/s" in out
    assert "exo_daemon.simulation.backend" in json.loads(modules.read_text())
    tau_l, tau_r, speed = watch.truth[-1]
    assert isinstance(tau_l, float) and isinstance(tau_r, float) and speed == 1.0  # the treadmill's speed, simulation.speed_mps


def _exo(*args: str, folder: Path, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([EXO, *args], capture_output=True, text=True, timeout=timeout, env=os.environ | {"EXO_CONFIG_DIR": str(folder)})


def _folder_with(tmp_path: Path, motors: dict | None) -> Path:
    folder = tmp_path / "config"
    shutil.copytree(ROOT / "config", folder)
    exo = yaml.safe_load((folder / "exo.yaml").read_text())
    exo.pop("motors")
    if motors is not None:
        exo["motors"] = motors
    exo["network"]["listen"] = [f"tcp/127.0.0.1:{free_port()}"]
    (folder / "exo.yaml").write_text(yaml.safe_dump(exo, sort_keys=False))
    return folder


def test_an_unknown_backend_is_refused_naming_the_key_and_the_installed_ones(tmp_path):
    folder = _folder_with(tmp_path, {"backend": "ak80-usb"})
    why = "exo.yaml: motors.backend: no motor backend 'ak80-usb' is installed: expected one of 'can', 'simulated'"
    with pytest.raises(ConfigError) as err:
        load_exo_config(folder / "exo.yaml")
    assert str(err.value).startswith(why)
    for args in (["daemon", "run"], ["motors", "check"], ["check-config"]):
        res = _exo(*args, folder=folder)
        rc = 78 if args == ["daemon", "run"] else 2  # `exo daemon run`: a config error, not restarted by systemd
        assert res.returncode == rc and why in res.stderr and "Traceback" not in res.stderr, (args, res.stderr)


def test_a_config_that_names_no_backend_drives_no_motors_but_sim_still_simulates(tmp_path):
    folder = _folder_with(tmp_path, {"backend": None})
    why = "motors.backend: not set: name the motors the daemon drives, one of 'can', 'simulated'"
    for args in (["daemon", "run"], ["motors", "check"], ["check-config"]):
        res = _exo(*args, folder=folder)
        rc = 78 if args == ["daemon", "run"] else 2  # `exo daemon run`: a config error, not restarted by systemd
        assert res.returncode == rc and why in res.stderr and "Traceback" not in res.stderr, (args, res.stderr)
    # `exo daemon sim` is the simulated exo whatever motors.backend says (here: real CAN nobody listens on)
    can_folder = config_folder(tmp_path / "can", free_port(), free_port(), source=ROOT / "config")
    res = _exo("daemon", "sim", "--duration", "1", folder=can_folder)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("exo daemon: simulated exo, treadmill at 1 m/s")

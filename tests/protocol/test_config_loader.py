import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from exo_pbbo.settings import PbBOConfig, load_pbbo_config
from exo_protocol.config_loader import ConfigError, build
from exo_protocol.safe_bounds import SafeBounds
from tests.helpers import EXO, ExoProc, free_port, wait_for

ROOT = Path(__file__).resolve().parents[2]


def test_shipped_config_loads():
    cfg = load_pbbo_config()
    assert cfg.optimizer.sigma_n == 0.1
    assert cfg.safe_bounds.array().shape == (6, 2)


@pytest.mark.parametrize(
    "data, path, words",
    [
        ({"optimizer": {"thetta": 1}}, "optimizer.thetta", "unknown key"),
        ({"optimizer": {"theta": "abc"}}, "optimizer.theta", "expected a number"),
        ({"optimizer": {"theta": -1}}, "optimizer.theta", "> 0"),
        ({"optimizer": {"n_candidates": 1.5}}, "optimizer.n_candidates", "integer"),
        ({"optimizer": {"kernel": "matern"}}, "optimizer.kernel", "one of"),
        ({"safe_bounds": {"a1": [3, 30]}}, "safe_bounds.a2", "knots could cross"),
        ({"safe_bounds": {"b1": [5, 1]}}, "safe_bounds.b1", "low < high"),
        ({"safe_bounds": {"b1": [5]}}, "safe_bounds.b1", "2 items"),
        ({"initial_profile": [1, 5, 37, 1, 65, -9]}, "initial_profile", "a1=1"),
        ({"protocol": {"adaptive_sampling": True}}, "protocol.adaptive_sampling", "unknown key"),
    ],
)
def test_bad_values_name_the_key(data, path, words):
    with pytest.raises(ConfigError) as err:
        build(PbBOConfig, data)
    assert err.value.path == path
    assert words in str(err.value)


def test_bad_file_names_file_and_key(tmp_path):
    p = tmp_path / "pbbo.yaml"
    p.write_text(yaml.safe_dump({"optimizer": {"gamma": 2}}))
    with pytest.raises(ConfigError, match=r"pbbo.yaml: optimizer.gamma: expected a value <= 1"):
        load_pbbo_config(p)
    p.write_text("optimizer: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_pbbo_config(p)


def test_safe_bounds_from_array_refuses_crossing():
    arr = SafeBounds().array()
    arr[2] = [20, 48]
    with pytest.raises(ValueError, match="knots could cross"):
        SafeBounds.from_array(arr)


def test_a_device_id_that_no_status_could_carry_is_refused():
    from exo_daemon.settings import ExoConfig, load_exo_config
    from exo_protocol.config_loader import to_dict

    for bad in ("x" * 65, "", "exo 1", "exo/1", "*"):
        d = to_dict(load_exo_config())
        d["device_id"] = bad
        with pytest.raises(ConfigError, match="a device id is 1 to 64") as err:
            build(ExoConfig, d)
        assert err.value.path == "device_id"


@pytest.mark.parametrize(
    "section, data, path",
    [
        ("control", {"cpu_latency_us": -3}, "control.cpu_latency_us"),
        ("control", {"cpu_affinity": "0"}, "control.cpu_affinity"),
        ("control", {"cpu_affinity": [0.5]}, "control.cpu_affinity"),
        ("simulation", {"realtime_transport": "udp"}, "simulation.realtime_transport"),
        ("simulation", {"motors_poll_s": 0.01}, "simulation.motors_poll_s"),
        ("network", {"remote_rate_hz": -1}, "network.remote_rate_hz"),
        ("network", {"remote_rate_hz": float("nan")}, "network.remote_rate_hz"),
        ("network", {"remote_batch_hz": 0}, "network.remote_batch_hz"),
        ("network", {"remote_batch_hz": "5"}, "network.remote_batch_hz"),
        ("network", {"remote_batch_hz": 40, "telemetry_rate_hz": 30}, "network.remote_batch_hz"),
        ("network", {"remote_batch_hz": 0.01, "remote_rate_hz": 25}, "network.remote_batch_hz"),
        ("network", {"recordings_folder": 5}, "network.recordings_folder"),
        ("network", {"recordings_folder": ""}, "network.recordings_folder"),
        ("network", {"recordings_folder": "walks\0"}, "network.recordings_folder"),
    ],
)
def test_bad_real_time_settings_name_the_key(section, data, path):
    from exo_daemon.settings import ExoConfig, load_exo_config
    from exo_protocol.config_loader import to_dict

    d = to_dict(load_exo_config())
    d[section].update(data)
    with pytest.raises(ConfigError) as err:
        build(ExoConfig, d)
    assert err.value.path.startswith(path)


def test_null_cpu_latency_makes_no_request():
    from exo_daemon.settings import ExoConfig, load_exo_config
    from exo_protocol.config_loader import to_dict

    d = to_dict(load_exo_config())
    d["control"]["cpu_latency_us"] = None
    assert build(ExoConfig, d).control.cpu_latency_us is None


def _exo(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([EXO, *args], capture_output=True, text=True, timeout=120)


def _unit_restart_prevented() -> set[int]:
    m = re.search(r"^RestartPreventExitStatus=(.*)$", (ROOT / "systemd" / "exo-daemon.service").read_text(), re.M)
    assert m, "the unit has no RestartPreventExitStatus="
    return {int(x) for x in m[1].split()}


@pytest.mark.slow
def test_an_exo_yaml_cut_short_empty_or_without_a_section_names_what_is_missing_and_is_not_restarted(tmp_path):
    shipped = (ROOT / "config" / "exo.yaml").read_text()
    cut = shipped.index("learning_gain: 0.5") + len("learning_gain: 0")  # a cut that still reads as a value
    without_safety = yaml.safe_load(shipped)
    without_safety.pop("safety")
    cases = {
        "cut": (shipped[:cut], "exo.yaml: control.acceleration_feedforward: required key is missing"),
        "empty": ("", "exo.yaml: is empty or holds only comments"),
        "comments": ("# nothing yet\n\n", "exo.yaml: is empty or holds only comments"),
        "no-safety": (yaml.safe_dump(without_safety), "exo.yaml: safety: required key is missing"),
    }
    prevented = _unit_restart_prevented()
    for name, (text, why) in cases.items():
        folder = tmp_path / name
        shutil.copytree(ROOT / "config", folder)
        (folder / "exo.yaml").write_text(text)
        checked = _exo("check-config", "--config", str(folder))
        assert checked.returncode == 2 and why in checked.stderr and "config OK" not in checked.stdout, (name, checked)
        run = _exo("daemon", "run", "--config", str(folder))
        assert run.returncode in prevented and run.returncode not in (0, 1), (name, run.returncode, run.stderr)
        assert f"config error: {why}" in run.stderr and "Traceback" not in run.stderr, (name, run.stderr)
        assert run.stderr.strip().count("\n") == 0, run.stderr  # one line


@pytest.mark.slow
def test_a_profiles_yaml_with_no_table_is_said_so_and_the_daemon_starts_with_no_torque_saying_why(tmp_path):
    folder = tmp_path / "config"
    shutil.copytree(ROOT / "config", folder)
    exo = yaml.safe_load((folder / "exo.yaml").read_text())
    exo["network"]["listen"] = [f"tcp/127.0.0.1:{free_port()}"]
    (folder / "exo.yaml").write_text(yaml.safe_dump(exo, sort_keys=False))
    (folder / "profiles.yaml").write_text("# the clinic's table goes here\n")  # comments only, no last good copy
    res = _exo("check-config", "--config", str(folder))
    assert res.returncode == 2 and "profiles.yaml: is empty or holds only comments" in res.stderr and "with no table" in res.stderr, res
    (folder / "profiles.yaml").write_text("profiles: []\n")  # an explicitly empty table
    res = _exo("check-config", "--config", str(folder))
    assert res.returncode == 0 and "warning: profiles.yaml has no rows" in res.stderr, res
    daemon = ExoProc("daemon", "run", "--config", str(folder), "--mode", "table")
    try:
        wait_for(lambda: any(line.startswith("exo daemon:") for line in daemon.lines) or daemon.p.poll() is not None, 60, "the start")
    finally:
        assert daemon.stop() == 0, daemon.text()
    text = daemon.text()
    assert "warning: no table: profiles.yaml has no rows in the default table" in text and "starting with assistance off" in text, text
    assert "starting off, NO TABLE" in text and "starting table" not in text, text

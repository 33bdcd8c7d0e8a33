"""Bringing up a new exo: motors check and zero, speed-model calibration, assistance on and off,
config values that would break the safety promises. Each command is run as a process."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from exo_daemon.settings import ZERO_TORQUE_BOUND_S, load_exo_config, zero_torque_time_s
from exo_protocol.config_loader import ConfigError
from tests.daemon.test_deployed_daemon import Motors, config_folder
from tests.helpers import free_port

ROOT = Path(__file__).resolve().parents[2]
EXO = str(Path(sys.executable).with_name("exo"))


def exo(*args: str, stdin: str | None = None, timeout: float = 60, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run([EXO, *args], capture_output=True, text=True, input=stdin, timeout=timeout, env=os.environ | env)


def test_motors_check_on_the_simulated_exo_prints_each_motor():
    res = exo("motors", "check", EXO_CONFIG_DIR="", XDG_CONFIG_HOME="/nonexistent")
    assert res.returncode == 0, res.stderr
    # the first line says these are no real motors, and which config said so
    from exo_protocol.config_loader import shipped_config_files

    first, shipped = res.stdout.splitlines()[0], shipped_config_files()["exo.yaml"]
    assert first == f"motors: the simulated exo, no hardware (motors.backend: simulated); config {shipped}", first
    assert "1 (left)" in res.stdout and "2 (right)" in res.stdout and "all motors answered, no errors" in res.stdout


def test_motors_check_over_socketcand_names_a_silent_motor(tmp_path):
    port = free_port()
    folder = config_folder(tmp_path, port, free_port(), source=ROOT / "config")
    motors = Motors(folder, port, exo_command=Path(EXO))
    try:
        ok = exo("motors", "check", "--config", str(folder))
        assert ok.returncode == 0, ok.stdout + ok.stderr
        assert ok.stdout.startswith(f"motors: motors.backend: can, can.interface: socketcand on 127.0.0.1:{port}"), ok.stdout
        assert f"config {folder / 'exo.yaml'}" in ok.stdout.splitlines()[0]
        d = yaml.safe_load((folder / "exo.yaml").read_text())
        d["can"]["right_motor_id"] = 5
        (folder / "exo.yaml").write_text(yaml.safe_dump(d))
        res = exo("motors", "check", "--config", str(folder))
        assert res.returncode == 1
        assert "motor 5 (right): no reply" in res.stdout and "can.right_motor_id" in res.stdout
        assert "1 of 2 motors need attention" in res.stdout
    finally:
        motors.close()
    assert any("motor 1 exit" in ln for ln in motors.lines), "check must leave the motors out of motor mode"


@pytest.mark.slow
def test_motors_zero_asks_first_and_verifies_the_new_zero():
    refused = exo("motors", "zero", stdin="no\n")
    assert refused.returncode == 1 and "not zeroed: nothing was sent" in refused.stdout
    eof = exo("motors", "zero", stdin="")
    assert eof.returncode == 1 and "Traceback" not in eof.stderr
    res = exo("motors", "zero", stdin="zero\n")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "motor 1 (left): zeroed, reads" in res.stdout and "motor 2 (right): zeroed, reads" in res.stdout


@pytest.mark.slow
def test_motors_commands_say_what_is_wrong_without_a_traceback(tmp_path):
    folder = config_folder(tmp_path, free_port(), free_port(), source=ROOT / "config")  # nothing listens on the CAN port
    res = exo("motors", "check", "--config", str(folder))
    assert res.returncode == 1 and "cannot open the socketcand bus" in res.stderr and "Traceback" not in res.stderr
    (tmp_path / "bad.yaml").write_text("can:\n  left_motor_id: one\n")
    res = exo("motors", "check", "--config", str(tmp_path / "bad.yaml"))
    assert res.returncode == 2 and "can.left_motor_id: expected an integer" in res.stderr


@pytest.mark.parametrize(
    ("section", "key", "value", "why"),
    [
        ("actuator", "release_rate_nm_s", 0.001, "actuator.release_rate_nm_s: torque would reach zero"),
        ("safety", "max_joint_angle_rad", 100, "safety.max_joint_angle_rad: expected a value <= 2"),
        ("safety", "reply_timeout_s", 0.5, "safety.reply_timeout_s: expected a value <= 0.015"),
        ("actuator", "peak_torque", 40.0, "actuator.peak_torque: expected <= can.t_max"),
    ],
)
def test_config_that_would_break_a_safety_promise_is_refused_at_load(tmp_path, section, key, value, why):
    p = tmp_path / "exo.yaml"
    p.write_text(yaml.safe_dump({section: {key: value}}))
    with pytest.raises(ConfigError, match=why):
        load_exo_config(p)
    res = exo("daemon", "sim", "--config", str(p), "--duration", "1")
    assert res.returncode == 2 and why in res.stderr


def test_every_config_the_loader_accepts_keeps_the_zero_torque_bound():
    cfg = load_exo_config()
    assert zero_torque_time_s(cfg) <= ZERO_TORQUE_BOUND_S


def test_check_config_checks_the_laptop_bounds_against_the_daemon_torque_limit(tmp_path):
    folder = tmp_path / "config"
    shutil.copytree(ROOT / "config", folder)
    assert exo("check-config", "--config", str(folder)).returncode == 0
    d = yaml.safe_load((folder / "pbbo.yaml").read_text())
    d["safe_bounds"]["b3"] = [-20, -4]
    (folder / "pbbo.yaml").write_text(yaml.safe_dump(d))
    res = exo("check-config", "--config", str(folder))
    assert res.returncode == 2 and "safe_bounds.b3: [-20, -4] Nm reaches beyond exo.yaml's actuator.peak_torque 15 Nm" in res.stderr
    res = exo("check-config", "--config", str(folder / "nothing"))
    assert res.returncode == 2 and "not a folder" in res.stderr


# --- speed-model calibration -------------------------------------------------------------------
def test_calibrate_refuses_what_cannot_make_a_fit(tmp_path):
    cases = {
        "one speed": ("1.1,1.0\n1.1,1.0\n1.1,1.0\n", "need pairs at three or more speeds"),
        "nan": ("1.3,0.6\nnan,1.0\n0.95,1.4\n", ":2: a cycle time and a speed must be finite"),
        "two speeds": ("1.3,0.6\n1.1,1.0\n1.3,0.6\n", "got 2 (0.6, 1 m/s)"),
        "garbage": ("1.3,0.6\nfast,slow\n", ":2: expected 'cycle_time_s,speed_mps'"),
        "columns swapped": ("speed_mps,cycle_time_s\n0.6,1.3\n1.0,1.1\n1.4,0.95\n", ":1: the header must begin 'cycle_time_s,speed_mps'"),
        "not a walk": ("1.3,0.6\n1.1,1.0\n0.001,400\n", ":3: not a walk"),
    }
    for name, (text, why) in cases.items():
        p = tmp_path / f"{name}.csv"
        p.write_text(text)
        res = exo("daemon", "calibrate", str(p))
        assert res.returncode == 2 and why in res.stderr, (name, res.stderr)
        assert "speed_a:" not in res.stdout
    for path, why in ((tmp_path / "missing.csv", "file not found"), (tmp_path, "is a directory")):
        res = exo("daemon", "calibrate", str(path))
        assert res.returncode == 2 and why in res.stderr and "Traceback" not in res.stderr


@pytest.mark.slow
def test_calibrate_records_a_running_daemon_fits_and_writes_keeping_comments(tmp_path):
    pairs = tmp_path / "pairs.csv"
    for speed in (0.6, 1.0, 1.4):
        port = free_port()
        daemon = subprocess.Popen(
            [
                EXO,
                "daemon",
                "sim",
                "--listen",
                f"tcp/127.0.0.1:{port}",
                "--network",
                "--speed",
                str(speed),
                "--duration",
                "0",
                "--pace",
                "6",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            assert "simulated exo" in daemon.stdout.readline()
            time.sleep(0.5)
            res = exo(
                "daemon", "calibrate", str(pairs), "--record", "--speed", str(speed), "--strides", "6", "--connect", f"tcp/127.0.0.1:{port}"
            )
            assert res.returncode == 0, res.stderr
            assert f"appended 6 pairs at {speed:g} m/s" in res.stdout
        finally:
            daemon.terminate()
            daemon.communicate(timeout=20)
    folder = tmp_path / "config"
    shutil.copytree(ROOT / "config", folder)
    before = (folder / "exo.yaml").read_text()
    res = exo("daemon", "calibrate", str(pairs), "--write", "--config", str(folder))
    assert res.returncode == 0, res.stderr
    assert "RMSE" in res.stdout and "R^2" in res.stdout and "mean residual" in res.stdout
    after = (folder / "exo.yaml").read_text()
    cfg = load_exo_config(folder / "exo.yaml")
    # the simulated wearer walks by the configured model, so the fit finds it again
    for v in (0.6, 1.0, 1.4):
        from exo_daemon.gait.cycle_detector import cycle_from_speed, speed_from_cycle

        t = cycle_from_speed(v, 7.2, 0.2, -2.0)
        assert abs(speed_from_cycle(t, cfg.gait.speed_a, cfg.gait.speed_b, cfg.gait.speed_k) - v) < 0.03
    changed = [(a, b) for a, b in zip(before.splitlines(), after.splitlines()) if a != b]
    # the speed model, and the wearer's flat-ground mean hip angle from the recording's six columns
    # (flat rows only: the slope's per-grade figures stay as configured); the angle's line is
    # unchanged when the fit rounds to the shipped value
    keys = [a.split(":")[0].strip() for a, _ in changed]
    assert keys in (["speed_a", "speed_b", "speed_k", "hip_flat_mean_rad"], ["speed_a", "speed_b", "speed_k"]), changed
    fitted = re.search(r"flat-ground mean hip angle (-?[\d.]+) rad", res.stdout)
    assert fitted and cfg.gait.hip_flat_mean_rad == pytest.approx(float(fitted[1]), abs=5e-5), res.stdout
    assert "the slope's figures" in res.stdout and "no rows on a grade" in res.stdout
    assert all(("#" in a) == ("#" in b) for a, b in changed)  # comments kept


def test_calibrate_record_without_a_daemon_fails_fast(tmp_path):
    t0 = time.monotonic()
    res = exo("daemon", "calibrate", str(tmp_path / "p.csv"), "--record", "--speed", "1.0", "--connect", f"tcp/127.0.0.1:{free_port()}")
    assert res.returncode != 0 and "Traceback" not in res.stderr
    assert time.monotonic() - t0 < 40  # its few seconds of waiting, and a start-up on a loaded machine


@pytest.mark.slow
def test_calibrate_write_with_no_config_named_writes_the_users_copy_never_the_shipped_file(tmp_path):
    """Without --config or $EXO_CONFIG_DIR the fit goes into the user's own exo.yaml, made from
    the shipped one; the installed (here: the repository's) file is never written."""
    from exo_protocol.config_loader import shipped_config_files

    shipped = shipped_config_files()["exo.yaml"]
    before = shipped.read_bytes()
    pairs = tmp_path / "pairs.csv"
    rows = [(1.38, 0.6), (1.40, 0.6), (1.16, 1.0), (1.15, 1.0), (1.02, 1.4), (1.01, 1.4)]
    pairs.write_text("cycle_time_s,speed_mps\n" + "".join(f"{t},{v}\n" for t, v in rows))
    home = tmp_path / "home"
    res = exo("daemon", "calibrate", str(pairs), "--write", EXO_CONFIG_DIR="", XDG_CONFIG_HOME=str(home))
    assert res.returncode == 0, res.stdout + res.stderr
    own = home / "exo-pbbo" / "exo.yaml"
    assert f"into {own}" in res.stdout and "--config /etc/exo-pbbo" in res.stdout, res.stdout
    assert shipped.read_bytes() == before
    assert load_exo_config(own).gait.speed_a != load_exo_config(shipped).gait.speed_a
    again = exo("daemon", "calibrate", str(pairs), "--write", EXO_CONFIG_DIR="", XDG_CONFIG_HOME=str(home))
    assert again.returncode == 0 and f"into {own}" in again.stdout and shipped.read_bytes() == before


@pytest.mark.parametrize("channel", ["vcan0\x1b[2J\nFAKE LINE\r", "", "can 0", "vcan0 > < rawmode"])
def test_a_can_channel_that_is_no_interface_name_is_refused_by_name(tmp_path, channel):
    """A channel goes into socketcand's < > words and onto the bring-up's terminal line."""
    folder = tmp_path / "config"
    shutil.copytree(ROOT / "config", folder)
    d = yaml.safe_load((folder / "exo.yaml").read_text())
    d["can"]["channel"] = channel
    (folder / "exo.yaml").write_text(yaml.safe_dump(d))
    for args in (["check-config"], ["motors", "check"]) if "\x1b" in channel else (["check-config"],):
        res = exo(*args, "--config", str(folder))
        out = res.stdout + res.stderr
        assert res.returncode == 2 and "can.channel: expected a name of printable ASCII" in out, out
        assert "\x1b" not in out and "Traceback" not in out


@pytest.mark.slow
def test_calibrate_write_goes_where_commands_read_and_a_full_disk_leaves_no_empty_copy(tmp_path):
    from tests.helpers import SmallDisk

    pairs = tmp_path / "pairs.csv"
    pairs.write_text("cycle_time_s,speed_mps\n1.38,0.6\n1.40,0.6\n1.16,1.0\n1.15,1.0\n1.02,1.4\n1.01,1.4\n")
    folder = tmp_path / "etc-exo-pbbo"
    shutil.copytree(ROOT / "config", folder)
    res = exo("daemon", "calibrate", str(pairs), "--write", EXO_CONFIG_DIR=str(folder), XDG_CONFIG_HOME=str(tmp_path / "xdg"))
    assert res.returncode == 0 and f"into {folder / 'exo.yaml'}" in res.stdout, res.stdout + res.stderr
    assert load_exo_config(folder / "exo.yaml").gait.speed_a != load_exo_config(ROOT / "config" / "exo.yaml").gait.speed_a
    with SmallDisk(tmp_path / "disk", 64 * 1024) as disk:
        disk.fill_up()
        env = os.environ | {"EXO_CONFIG_DIR": "", "XDG_CONFIG_HOME": str(disk.dir)}
        full = subprocess.run([EXO, "daemon", "calibrate", str(pairs), "--write"], capture_output=True, text=True, timeout=60, env=env,
                              preexec_fn=disk.preexec)  # fmt: skip
        left = sorted(p.name for p in (disk.dir / "exo-pbbo").iterdir()) if (disk.dir / "exo-pbbo").is_dir() else []
    assert full.returncode == 2 and "Traceback" not in full.stderr and "No space left on device" in full.stderr, full.stderr
    assert left == [], left  # no empty exo.yaml to hide the shipped one behind


@pytest.mark.slow
def test_a_sigterm_to_the_whole_process_group_stops_the_simulated_daemon_without_a_fault(tmp_path):
    """systemd (its control group), `timeout` and a terminal's Ctrl-C signal every process of
    the group: the simulated motors' own process must outlast the daemon's shutdown ramp."""
    import signal as sig

    port = free_port()
    folder = tmp_path / "config"
    shutil.copytree(ROOT / "config", folder)
    d = yaml.safe_load((folder / "exo.yaml").read_text())
    d["network"] |= {"listen": [f"tcp/127.0.0.1:{port}"]}
    (folder / "exo.yaml").write_text(yaml.safe_dump(d, sort_keys=False))
    p = subprocess.Popen([EXO, "daemon", "run", "--config", str(folder)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         start_new_session=True, env=os.environ | {"PYTHONUNBUFFERED": "1"})  # fmt: skip
    try:
        assert p.stdout is not None and p.stdout.readline().startswith("exo daemon:")
        time.sleep(1.0)
        os.killpg(p.pid, sig.SIGTERM)
        out, _ = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, sig.SIGKILL)
            p.wait()
    assert p.returncode == 0, out
    assert "CAN send failing" not in out and "shutdown complete" in out, out


def test_a_gait_write_keeps_mode_and_group_writes_nothing_through_a_planted_link_and_nothing_when_refused(tmp_path):
    """``calibrate --write`` as root into /etc/exo-pbbo, a folder the daemon's group may write."""
    from exo_daemon.gait.speed_calibration import write_gait_keys

    folder = tmp_path / "etc-exo-pbbo"
    shutil.copytree(ROOT / "config", folder)
    target = folder / "exo.yaml"
    os.chmod(target, 0o660)
    victim = tmp_path / "victim"
    victim.write_text("precious")
    planted = (".exo.yaml.new", ".exo-.yaml", ".exo.yaml.copy")
    for name in planted:
        (folder / name).symlink_to(victim)
    write_gait_keys(target, {"speed_k": -1.9})
    assert victim.read_text() == "precious" and not target.is_symlink()
    assert oct(target.stat().st_mode & 0o777) == oct(0o660) and load_exo_config(target).gait.speed_k == -1.9
    before = target.read_bytes()
    with pytest.raises(ConfigError, match="speed_k"):
        write_gait_keys(target, {"speed_k": 5.0})
    assert target.read_bytes() == before and sorted(p.name for p in folder.iterdir() if p.name.startswith(".exo")) == sorted(planted)


def test_a_refused_calibrate_write_leaves_no_copy_of_the_shipped_file(tmp_path):
    """A user's own copy hides every later default: it is made only with a change that loads."""
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("cycle_time_s,speed_mps\n1.38,0.6\n1.40,0.6\n1.16,1.0\n1.15,1.0\n1.02,1.4\n1.01,1.4\n")
    home = tmp_path / "xdg"
    (home / "exo-pbbo").mkdir(parents=True)
    (home / "exo-pbbo" / "exo.yaml").mkdir()  # cannot be replaced: the write fails after the fit
    res = exo("daemon", "calibrate", str(pairs), "--write", EXO_CONFIG_DIR="", XDG_CONFIG_HOME=str(home))
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stdout + res.stderr
    home2 = tmp_path / "xdg2"
    bad = tmp_path / "fast.csv"
    bad.write_text("cycle_time_s,speed_mps\n1.0,0.6\n1.0,1.0\n1.0,1.4\n")  # one cycle time: the fit is refused
    res = exo("daemon", "calibrate", str(bad), "--write", EXO_CONFIG_DIR="", XDG_CONFIG_HOME=str(home2))
    assert res.returncode == 2 and not (home2 / "exo-pbbo" / "exo.yaml").exists(), res.stdout + res.stderr


def test_record_every_run_refuses_a_device_id_no_recording_name_can_begin_with(tmp_path):
    folder = tmp_path / "config"
    shutil.copytree(ROOT / "config", folder)
    d = yaml.safe_load((folder / "exo.yaml").read_text())
    d["device_id"] = "_exo"
    d["network"] |= {"record_every_run": True, "recordings_folder": str(tmp_path / "recs"), "recordings_min_free_mb": 0}
    (folder / "exo.yaml").write_text(yaml.safe_dump(d))
    res = exo("check-config", "--config", str(folder))
    assert res.returncode == 2 and "network.record_every_run: its files are named after device_id" in res.stdout + res.stderr


def test_calibrate_record_refuses_a_speed_no_one_walks(tmp_path):
    res = exo("daemon", "calibrate", "--record", "--speed", "5", str(tmp_path / "rows.csv"))
    assert res.returncode == 2 and "--speed 5: not a walk" in res.stderr and not (tmp_path / "rows.csv").exists(), res.stderr

"""`exo daemon run` exactly as the systemd unit starts it, as shipped, against motors in a
process of their own.

The daemon is the ``exo-daemon`` wheel installed alone into a clean venv outside the checkout
(:mod:`tests.shipped`), as on the exo's computer. The unit's ExecStart line is read from the
unit that wheel ships and run with the unit's environment (EXO_CONFIG_DIR, a NOTIFY_SOCKET
this test listens on, WATCHDOG_USEC from WatchdogSec). The motors are that venv's
`exo motors simulate`, reached through python-can's real socketcand interface (CAN over TCP),
so nothing of the daemon is special-cased. The config folder is a copy of the shipped config.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import signal
import socket
import sqlite3
import subprocess
import threading
import time
from pathlib import Path

import pytest
import yaml
import zenoh

from exo_protocol import wire
from exo_protocol.zenoh_session import make_config
from tests.helpers import free_port, wait_for
from tests.shipped import shipped

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("shipped")]  # one worker builds the wheels and venvs


def _installed(what: str) -> Path:
    """A path in the shipped exo venv's ``exo_daemon`` package data."""
    venv = shipped().exo
    code = f"import importlib.resources as r; print(r.files('exo_daemon').joinpath('data', {what!r}))"
    out = subprocess.run([str(venv.python), "-c", code], capture_output=True, text=True, check=True, cwd=venv.path, env=venv.env())
    return Path(out.stdout.strip())


def exo() -> Path:
    """The shipped exo venv's ``exo`` command."""
    return shipped().exo.exo


def unit() -> Path:
    """The systemd unit the daemon's wheel ships."""
    return _installed("systemd") / "exo-daemon.service"


def unit_setting(name: str, unit_file: Path | None = None) -> str:
    """``name=`` of the shipped unit (or of ``unit_file``)."""
    m = re.search(rf"^{name}=(.*)$", (unit_file or unit()).read_text(), re.M)
    assert m, f"the unit has no {name}="
    return m.group(1).strip()


def exec_start() -> list[str]:
    """The unit's ExecStart, with the shipped venv's `exo` in place of the installed path."""
    argv = shlex.split(unit_setting("ExecStart"))
    assert Path(argv[0]).name == "exo" and argv[1:] == ["daemon", "run"], argv
    return [str(exo()), *argv[1:]]


def watchdog_usec(unit_file: Path | None = None) -> str:
    """The unit's WatchdogSec as systemd hands it over (WATCHDOG_USEC); the shipped unit, or
    ``unit_file`` (a test outside the shipped group: building the wheels once more costs half a minute)."""
    value = unit_setting("WatchdogSec", unit_file)
    assert value.endswith("s"), value
    return str(int(float(value[:-1]) * 1_000_000))


class NotifySocket:
    """The end of NOTIFY_SOCKET that systemd holds: collects (time, message) as they arrive."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.settimeout(0.2)
        self.messages: list[tuple[float, str]] = []
        self._stop = False
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop:
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            for line in data.decode().splitlines():
                self.messages.append((time.monotonic(), line))

    def times(self, message: str) -> list[float]:
        return [t for t, m in list(self.messages) if m == message]

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=2)
        self.sock.close()


def config_folder(tmp: Path, can_port: int, zenoh_port: int, source: Path | None = None, **safety) -> Path:
    """A copy of the shipped config (or of ``source``) set up as on an exo whose CAN is the
    simulated motors' socketcand."""
    folder = tmp / "etc-exo-pbbo"
    shutil.copytree(source or _installed("config"), folder)
    exo = yaml.safe_load((folder / "exo.yaml").read_text())
    exo["motors"] = {"backend": "can"}
    exo["can"] |= {"interface": "socketcand", "channel": "can0", "host": "127.0.0.1", "port": can_port}
    exo["network"] |= {"listen": [f"tcp/127.0.0.1:{zenoh_port}"], "lease_ms": 1000}
    exo["safety"] = exo.get("safety", {}) | safety
    (folder / "exo.yaml").write_text(yaml.safe_dump(exo, sort_keys=False))
    return folder


class Motors:
    """`exo motors simulate` on a free port; ``lines`` is what it printed. ``realtime`` runs it
    under SCHED_FIFO (root only), as the daemon's control thread runs on the exo."""

    def __init__(self, folder: Path, port: int, realtime: bool = False, exo_command: Path | None = None) -> None:
        """``exo_command``: the ``exo`` to run (default the shipped exo venv's)."""
        if exo_command is None:
            exo_command, env = shipped().exo.exo, shipped().exo.env()
        else:
            env = os.environ | {"PYTHONUNBUFFERED": "1"}
        cmd = [str(exo_command), "motors", "simulate", "--config", str(folder), "--port", str(port)]
        if realtime:
            cmd = ["chrt", "-f", "40", *cmd]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=folder)
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()
        wait_for(lambda: any(ln.startswith("listening") for ln in self.lines), 30, "the simulated motors to listen")

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())

    def disconnects(self) -> list[dict]:
        return [json.loads(ln.split(" ", 1)[1]) for ln in self.lines if ln.startswith("disconnected ")]

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(timeout=10)


def as_on_the_exo(folder: Path) -> bool:
    """Set the control thread to SCHED_FIFO 50 in ``folder``'s exo.yaml, as on the exo
    (``control.realtime_priority``), when this test may (root); True if it did. A busy test
    machine then cannot starve the loop into a fault; the simulated motors get 40 beside it."""
    if os.geteuid() != 0 or shutil.which("chrt") is None:
        return False
    exo = yaml.safe_load((folder / "exo.yaml").read_text())
    exo["control"]["realtime_priority"] = 50
    (folder / "exo.yaml").write_text(yaml.safe_dump(exo, sort_keys=False))
    return True


@pytest.fixture
def deployment(tmp_path):
    can_port, zenoh_port = free_port(), free_port()
    folder = config_folder(tmp_path, can_port, zenoh_port, stall_test_signal=True)
    motors = Motors(folder, can_port, realtime=as_on_the_exo(folder))
    notify = NotifySocket(tmp_path / "notify.sock")
    yield folder, motors, notify, f"tcp/127.0.0.1:{zenoh_port}"
    notify.close()
    motors.close()


def start_daemon(folder: Path, notify: NotifySocket, stderr=subprocess.PIPE, **env: str) -> subprocess.Popen:
    unit_env = {"EXO_CONFIG_DIR": str(folder), "NOTIFY_SOCKET": str(notify.path), "WATCHDOG_USEC": watchdog_usec()}
    venv_env = shipped().exo.env()
    return subprocess.Popen(exec_start(), stdout=subprocess.PIPE, stderr=stderr, text=True, env=venv_env | unit_env | env, cwd=folder)


class Watch:
    """A laptop-side Zenoh client: the latest status and the largest command in telemetry."""

    def __init__(self, endpoint: str) -> None:
        self.z = zenoh.open(make_config("client", [], [endpoint], False, 1000))
        self.keys = wire.keys("exo1")
        self.status: wire.Status | None = None
        self.max_u = 0.0
        self._subs = [
            self.z.declare_subscriber(self.keys.status, self._on_status),
            self.z.declare_subscriber(self.keys.telemetry, self._on_telemetry),
        ]

    def _on_status(self, sample: zenoh.Sample) -> None:
        self.status = wire.decode_as(sample.payload.to_bytes(), wire.Status)

    def _on_telemetry(self, sample: zenoh.Sample) -> None:
        msg = wire.decode_as(sample.payload.to_bytes(), wire.Telemetry)
        i = msg.columns.index("u_l")
        self.max_u = max([self.max_u, *(abs(r[i]) for r in msg.rows if r[i] is not None)])

    def ask(self, key: str, msg: wire.Message) -> wire.Message:
        for r in self.z.get(getattr(self.keys, key), payload=wire.encode(msg), timeout=5):
            assert r.ok is not None, r.err
            return wire.decode(r.ok.payload.to_bytes())
        raise AssertionError(f"no reply on {key}")

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.z.close()


def test_exec_start_runs_as_the_unit_does(deployment):
    folder, motors, notify, endpoint = deployment
    daemon = start_daemon(folder, notify)
    watch = None
    try:
        wait_for(lambda: notify.times("READY=1"), 30, "READY=1 on NOTIFY_SOCKET")
        watch = Watch(endpoint)
        wait_for(lambda: len(notify.times("WATCHDOG=1")) >= 3, 10, "WATCHDOG=1 to keep arriving")
        wait_for(lambda: watch.status is not None, 10, "a status over Zenoh")
        assert watch.status.mode == "off" and watch.status.state in ("off", "fault"), watch.status  # `run` starts with no torque
        time.sleep(1.0)
        assert watch.max_u == 0.0, "torque before it was asked for"
        # assistance on, as a person would from the laptop (after a reset, if the loaded test
        # machine let a reply come late at start: a fault until it is reset, as it must be)
        for _ in range(5):
            on = [str(exo()), "assist", "on", "--connect", endpoint, "--wait", "30"]
            res = subprocess.run(on, capture_output=True, text=True, timeout=90)
            if res.returncode == 0:
                break
            assert "reset first" in res.stderr, res.stderr
            reset = [str(exo()), "assist", "reset", "--connect", endpoint, "--wait", "30"]
            assert subprocess.run(reset, capture_output=True, timeout=90).returncode == 0
            time.sleep(0.5)
        assert res.returncode == 0, res.stderr
        wait_for(lambda: watch.status.state == "assist" and watch.status.mode == "table", 10, "assistance on")
        wait_for(lambda: watch.max_u > 1.0, 40, "torque flowing to the motors (after the walking gate recognizes strides)")
        # a trial applied over Zenoh, as a session does
        reply = watch.ask("apply", wire.Apply(mode="trial", params=[15, 5, 37, 1, 65, -9], label="trial A"))
        assert reply.ok, reply
        wait_for(lambda: watch.status.mode == "trial" and watch.status.label == "trial A", 10, "the trial applied")
        # the loop stalls (commissioning signal): the watchdog pings stop while it does
        before = len(notify.times("WATCHDOG=1"))
        t_stall = time.monotonic()
        daemon.send_signal(signal.SIGUSR1)
        time.sleep(4.0)
        # a check half an interval after the last ping may still see ticks from before the stall,
        # and on a loaded machine the signal and the check may come late
        quiet_from = t_stall + int(watchdog_usec()) / 1e6 / 2 + 1.0
        during = [t for t in notify.times("WATCHDOG=1") if quiet_from < t < t_stall + 4.0]
        assert not during, f"{len(during)} watchdog pings while the loop was stalled"
        wait_for(lambda: len(notify.times("WATCHDOG=1")) > before, 10, "the pings to resume after the stall")
        wait_for(lambda: watch.status.state == "fault", 10, "a fault: the replies went stale during the stall")
        # SIGTERM: ramp to zero, zero sent, out of motor mode, exit 0
        daemon.send_signal(signal.SIGTERM)
        out, err = daemon.communicate(timeout=20)
        assert daemon.returncode == 0, err
        assert "shutdown complete" in out
        assert notify.times("STOPPING=1")
        wait_for(lambda: motors.disconnects(), 10, "the motors to see the daemon go")
        last = motors.disconnects()[-1]
        assert last["mode"] == {"1": "exit", "2": "exit"}, last
        assert all(abs(t) < 0.01 for t in last["last_torque_nm"].values()), last
        assert max(last["max_torque_nm"].values()) > 1.0, last
    finally:
        if watch is not None:
            watch.close()
        if daemon.poll() is None:
            daemon.kill()


@pytest.mark.parametrize("delay_s", [0.2, 0.6, 1.2, 2.5, 4.0])
def test_sigterm_at_any_moment_of_start_up_is_a_clean_exit(deployment, delay_s):
    folder, motors, notify, _ = deployment
    daemon = start_daemon(folder, notify)
    time.sleep(delay_s)
    daemon.send_signal(signal.SIGTERM)
    out, err = daemon.communicate(timeout=30)
    if daemon.returncode == -signal.SIGTERM:
        # before Python had installed the daemon's handlers (a loaded machine): the default
        # action, which systemd counts as a clean stop; nothing may have been started yet
        time.sleep(0.5)
        assert not out and not motors.disconnects(), f"killed by SIGTERM at {delay_s} s after it had started: {out[-2000:]}"
    else:
        assert daemon.returncode == 0, f"exit {daemon.returncode} after SIGTERM at {delay_s} s: {err[-2000:]}"
    assert "Traceback" not in err


def test_a_missing_bus_is_one_line_and_exit_1_for_systemd_to_retry(tmp_path):
    folder = config_folder(tmp_path, free_port(), free_port())
    env = shipped().exo.env() | {"EXO_CONFIG_DIR": str(folder)}
    res = subprocess.run(exec_start(), capture_output=True, text=True, timeout=60, env=env, cwd=folder)
    assert res.returncode == 1
    assert "cannot open the socketcand bus" in res.stderr and "exo motors simulate" in res.stderr
    assert "Traceback" not in res.stderr


#: what the exo's computer must never load: the laptop's parts and their dependencies
LAPTOP_ONLY = ("viser", "matplotlib", "bleak", "playwright", "scipy", "exo_pbbo", "exo_panel", "exo_bench")


def imported_modules(stderr: str) -> set[str]:
    """The modules a process imported, from what ``PYTHONPROFILEIMPORTTIME=1`` made it print."""
    found = set()
    for line in stderr.splitlines():
        if line.startswith("import time:") and "|" in line:
            found.add(line.rsplit("|", 1)[1].strip())
    return found


def run_resetting_faults(
    cmd: list[str], watch: Watch, reset: list[str], resume: list[str], env: dict, cwd: Path
) -> subprocess.CompletedProcess:
    """Run ``cmd`` to its end (240 s at most), as a clinician watching the exo would: whenever
    ``watch`` sees the exo in fault, ``reset`` it, then ``resume`` the session until the resume
    is taken (refused while the session has not paused yet), a few times at most."""
    out, err = cwd / "session-stdout.txt", cwd / "session-stderr.txt"
    with out.open("w") as o, err.open("w") as e:
        proc = subprocess.Popen(cmd, stdout=o, stderr=e, text=True, env=env, cwd=cwd)
        deadline, last_reset = time.monotonic() + 240, 0.0
        try:
            while proc.poll() is None:
                assert time.monotonic() < deadline, "the session did not end within 240 s"
                if watch.status is not None and watch.status.state == "fault" and time.monotonic() - last_reset > 2:
                    subprocess.run(reset, capture_output=True, timeout=30, env=env)
                    for _ in range(10):
                        if proc.poll() is not None or subprocess.run(resume, capture_output=True, timeout=60, env=env).returncode == 0:
                            break
                        time.sleep(1.0)
                    last_reset = time.monotonic()
                time.sleep(0.2)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return subprocess.CompletedProcess(cmd, proc.returncode, out.read_text(), err.read_text())


def test_the_deployed_daemon_imports_nothing_of_the_laptop_and_a_laptop_session_runs_against_it(deployment, tmp_path):
    folder, motors, notify, endpoint = deployment
    profile = tmp_path / "daemon-stderr.txt"  # the import profile is long: a file, not a pipe nobody drains
    daemon = start_daemon(folder, notify, stderr=profile.open("w"), PYTHONPROFILEIMPORTTIME="1")
    laptop = shipped().laptop
    try:
        wait_for(lambda: notify.times("READY=1"), 60, "READY=1 on NOTIFY_SOCKET")
        # the laptop: its own venv, its own folder, reaching the daemon over Zenoh only
        env = laptop.env() | {"EXO_CONFIG_DIR": str(tmp_path / "laptop-config")}
        shutil.copytree(_installed("config"), tmp_path / "laptop-config")
        pbbo_cfg = subprocess.run(
            [str(laptop.python), "-c", "import importlib.resources as r; print(r.files('exo_pbbo').joinpath('data', 'config'))"],
            capture_output=True, text=True, check=True, env=env, cwd=tmp_path,
        ).stdout.strip()  # fmt: skip
        shutil.copytree(pbbo_cfg, tmp_path / "laptop-config", dirs_exist_ok=True)
        # the one validation pair's vote depends on the torque the wearer felt, which a loaded
        # machine changes: the profile is written whatever it validates at
        laptop_pbbo = tmp_path / "laptop-config" / "pbbo.yaml"
        laptop_pbbo.write_text(laptop_pbbo.read_text().replace("accept_min_va: 0.5", "accept_min_va: 0.0", 1))
        assert "accept_min_va: 0.0" in laptop_pbbo.read_text()
        store = tmp_path / "sessions.db"
        cmd = [str(laptop.exo), "session", "--store", str(store), "run", "--add-wearer", "--wearer", "kim", "--speed", "1.0",
               "--simulated-wearer", "3", "--votes", "3", "--validation", "1", "--strides", "1", "--connect", endpoint,
               "--quiet"]  # fmt: skip
        # As a clinician would: assistance on; if the loaded test machine lets a motor reply come
        # late (a fault, as it must be), reset it and resume the session it paused; a session
        # refused at its start is run again, and resumes where its store says.
        watch = Watch(endpoint)
        try:
            for _ in range(4):
                for op in ("reset", "on"):
                    op_cmd = [str(laptop.exo), "assist", op, "--connect", endpoint, "--wait", "30"]
                    subprocess.run(op_cmd, capture_output=True, timeout=90, env=env)
                reset = [str(laptop.exo), "assist", "reset", "--connect", endpoint, "--wait", "30"]
                resume = [str(laptop.exo), "session", "resume", "--connect", endpoint, "--wait", "20"]
                res = run_resetting_faults(cmd, watch, reset, resume, env, tmp_path)
                if res.returncode == 0 or "in fault" not in res.stderr:
                    break
        finally:
            watch.close()
        assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
        assert "optimized profile written to kim's table at 1 m/s" in res.stdout, res.stdout[-2000:]
        with sqlite3.connect(store) as db:
            assert db.execute("SELECT COUNT(*) FROM votes").fetchone()[0] == 4  # 3 votes + 1 validation pair
        daemon.send_signal(signal.SIGTERM)
        daemon.communicate(timeout=30)
    finally:
        if daemon.poll() is None:
            daemon.kill()
    err = profile.read_text()
    assert daemon.returncode == 0, err[-3000:]
    modules = imported_modules(err)
    assert "exo_daemon.assembly" in modules and "zenoh" in modules, "no import profile from the daemon"
    loaded = sorted(m for m in modules if m.split(".")[0] in LAPTOP_ONLY)
    assert not loaded, f"the deployed daemon imported the laptop's {loaded}"
    simulated = sorted(m for m in modules if m.startswith("exo_daemon.simulation"))
    assert not simulated, f"the daemon on the can backend imported the simulation: {simulated}"

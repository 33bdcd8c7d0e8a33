"""Helpers the tests share: free ports, waiting with a reason, a daemon on a thread, small configs."""

import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from exo_daemon.assembly import build_daemon
from exo_daemon.control.table_file import load_profile_table
from exo_daemon.network.node import DaemonNode
from exo_daemon.settings import ExoConfig, load_exo_config
from exo_daemon.simulation.backend import SimulatedMotors
from exo_daemon.simulation.walker import Treadmill
from exo_pbbo.settings import PbBOConfig, load_pbbo_config
from exo_protocol.config_loader import build, to_dict

EXO = str(Path(sys.executable).with_name("exo"))


class ExoProc:
    """An ``exo`` command run as a process, its output lines kept (stdout and stderr together)."""

    def __init__(self, *args: str, exe: str = EXO, env: dict[str, str] | None = None) -> None:
        """``exe`` the ``exo`` to run (the checkout's venv's by default), with ``env`` (this process's)."""
        env = (dict(os.environ) if env is None else env) | {"PYTHONUNBUFFERED": "1"}
        self.p = subprocess.Popen([exe, *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            self.lines.append(line.rstrip())

    def text(self) -> str:
        return "\n".join(self.lines)

    def wait(self, timeout: float = 180) -> int:
        return self.p.wait(timeout=timeout)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 20) -> int:
        """Signal it (SIGTERM) and wait; killed if it has not exited within ``timeout`` s."""
        if self.p.poll() is None:
            self.p.send_signal(sig)
            try:
                self.p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()
        return self.p.returncode


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class RunningDaemon:
    """A daemon with its Zenoh node, its loop on a thread in simulated time (paced)."""

    def __init__(self, endpoint: str, table_path, pace: float = 8.0, **net) -> None:
        d = to_dict(load_exo_config())
        d["network"] |= {"listen": [endpoint]} | net
        self.cfg = build(ExoConfig, d)
        self.dm = build_daemon(self.cfg, load_profile_table(), SimulatedMotors(self.cfg, Treadmill(1.0), pace=pace))
        self.node = DaemonNode(self.cfg, self.dm.loop, self.dm.profile, table_path)
        self.thread = threading.Thread(target=self.dm.loop.run, args=(None,), daemon=True)

    def __enter__(self):
        self.node.start()
        self.dm.loop.supervisor.request_assist()
        self.thread.start()
        end = time.monotonic() + 10
        while self.dm.loop.supervisor.state.value != "assist" and time.monotonic() < end:
            time.sleep(0.01)
        return self

    def __exit__(self, *exc):
        self.dm.loop.request_stop()
        self.thread.join(timeout=10)
        self.node.close()
        self.dm.close()


def wait_for(cond, timeout: float = 20.0, what: str = "condition") -> None:
    """Poll ``cond`` until true; fail the test saying what did not happen."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def small_config(votes: int = 6, val: int = 3) -> PbBOConfig:
    """The protocol shortened to exactly ``votes`` + ``val`` comparisons (the fixed stopping rule),
    300 candidates (fast tests)."""
    d = to_dict(load_pbbo_config())
    d["protocol"] |= {"votes": votes, "validation_pairs": val}
    d["protocol"]["stopping"]["rule"] = "fixed"
    d["optimizer"]["n_candidates"] = 300
    return build(PbBOConfig, d)


@dataclass(frozen=True)
class Tool:
    """A program a test area needs from the machine, and how to install it."""

    area: str  # what goes untested without it
    program: str
    install: str

    def missing(self) -> bool:
        return shutil.which(self.program) is None


TOOLS = {
    "chromium": Tool("the panel in a real browser", "chromium", "apt-get install -y chromium"),
    "systemd-analyze": Tool("the systemd unit", "systemd-analyze", "apt-get install -y systemd"),
    "openssl": Tool("the TLS router and its ACL", "openssl", "apt-get install -y openssl"),
}
#: Areas a run may skip when their tool is missing, e.g. ``EXO_TESTS_MAY_SKIP=chromium,openssl``.
MAY_SKIP = {t.strip() for t in os.environ.get("EXO_TESTS_MAY_SKIP", "").split(",") if t.strip()}


def needs(tool: str) -> pytest.MarkDecorator:
    """Mark a test (or a module, as ``pytestmark``) as needing ``tool`` (a key of :data:`TOOLS`).

    A missing tool fails the test with how to install it, unless ``EXO_TESTS_MAY_SKIP``
    names it: then it is skipped and the run ends with a banner naming the untested area.
    """
    if tool not in TOOLS:
        raise KeyError(f"unknown tool {tool!r} (known: {', '.join(TOOLS)})")
    return pytest.mark.needs(tool)


def communicate_or_stacks(proc: subprocess.Popen, timeout: float) -> tuple[str, str]:
    """``proc.communicate(timeout)``; if it does not end in time, SIGABRT (the ``exo`` command
    prints every thread's stack then) and fail the test with those stacks."""
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        try:
            _, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        pytest.fail(f"{proc.args!r} did not end within {timeout:g} s; its stacks:\n{(err or '')[-6000:]}")


def realtime_as_deployed(cfg: ExoConfig) -> ExoConfig:
    """``cfg`` with the control thread at SCHED_FIFO 50, as on the exo (``control.realtime_priority``;
    the simulated motors' process takes 49), when this process may raise it (root): a busy
    test machine then cannot starve the loop or its motors into a fault. Unchanged otherwise."""
    try:
        os.sched_get_priority_max(os.SCHED_FIFO)
    except (AttributeError, OSError):
        return cfg
    if os.geteuid() != 0:
        return cfg
    d = to_dict(cfg)
    d["control"]["realtime_priority"] = 50
    return build(ExoConfig, d)


class SmallDisk:
    """A folder where writes fail once ``room`` bytes are used: a tmpfs of that size when this
    process may mount one (root: ENOSPC, a full disk as it is), else the folder as it is and
    RLIMIT_FSIZE at ``room`` in the children started with :attr:`preexec` (EFBIG once a file
    would grow past it; SIGXFSZ ignored). ``EXO_TESTS_FULL_DISK=rlimit`` forces the second."""

    def __init__(self, folder: Path, room: int) -> None:
        self.dir, self.room = folder, room
        self.kind = "rlimit"
        folder.mkdir(parents=True, exist_ok=True)
        if os.environ.get("EXO_TESTS_FULL_DISK") != "rlimit" and os.geteuid() == 0 and shutil.which("mount"):
            res = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={room}", "tmpfs", str(folder)], capture_output=True)
            if res.returncode == 0:
                self.kind = "tmpfs"

    def fill_up(self) -> None:
        """No room left from now on: the tmpfs filled by a file, or the children's limit at the
        size of the largest file there now (so any file that grows fails)."""
        if self.kind == "tmpfs":
            try:
                with (self.dir / "filler").open("ab", buffering=0) as f:
                    while True:
                        f.write(b"\0" * 4096)
            except OSError:
                pass
        else:
            self.room = max([p.stat().st_size for p in self.dir.iterdir() if p.is_file()] + [0])

    def preexec(self) -> None:
        if self.kind == "rlimit":
            import resource

            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            resource.setrlimit(resource.RLIMIT_FSIZE, (self.room, self.room))

    def free(self) -> None:
        """Room again (the filler gone, no limit for children started afterwards)."""
        (self.dir / "filler").unlink(missing_ok=True)
        self.kind = "free" if self.kind == "rlimit" else self.kind

    def close(self) -> None:
        if self.kind == "tmpfs":
            subprocess.run(["umount", "-l", str(self.dir)], capture_output=True)

    def __enter__(self) -> "SmallDisk":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""Faults as a clinician meets them, through the processes as deployed: `exo daemon run` on
socketcand (python-can's bus over TCP) to `exo motors simulate`, through a proxy in the test
that can add frames to what the motors send; `exo assist reset` and `exo status` over Zenoh
on loopback. And servers that say nothing, or garbage, to `exo motors` and `exo daemon run`."""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from exo_daemon.motors.can_ak80 import pack_mit_reply
from exo_daemon.settings import load_exo_config
from tests.daemon.test_deployed_daemon import Motors, as_on_the_exo, config_folder
from tests.helpers import ExoProc, free_port, wait_for

ROOT = Path(__file__).resolve().parents[2]
EXO = str(Path(sys.executable).with_name("exo"))
CFG = load_exo_config(ROOT / "config" / "exo.yaml")
PLAUSIBLE_S = 6.0  # safety.fault_reset_plausible_s in the test's config


def exo(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([EXO, *args], capture_output=True, text=True, timeout=timeout, env=os.environ | {"PYTHONUNBUFFERED": "1"})


class Proxy:
    """A TCP proxy between the daemon and a socketcand server; :meth:`inject` adds bytes to what
    the server sends, between two of its messages."""

    def __init__(self, upstream_port: int) -> None:
        self.upstream_port = upstream_port
        self.srv = socket.create_server(("127.0.0.1", 0))
        self.port = self.srv.getsockname()[1]
        self._inject: list[bytes] = []
        self._lock = threading.Lock()
        self._stop = False
        threading.Thread(target=self._run, daemon=True).start()

    def inject(self, data: bytes) -> None:
        with self._lock:
            self._inject.append(data)

    def _run(self) -> None:
        self.srv.settimeout(0.2)
        while not self._stop:
            try:
                down, _ = self.srv.accept()
            except TimeoutError:
                continue
            except OSError:  # closed
                return
            up = socket.create_connection(("127.0.0.1", self.upstream_port))
            buf = b""
            try:
                while not self._stop:
                    ready, _, _ = select.select([down, up], [], [], 0.01)
                    if down in ready:
                        chunk = down.recv(65536)
                        if not chunk:
                            break
                        up.sendall(chunk)
                    if up in ready:
                        chunk = up.recv(65536)
                        if not chunk:
                            break
                        buf += chunk
                    cut = buf.rfind(b">") + 1  # whole messages only, so that an injection falls between two
                    if cut:
                        down.sendall(buf[:cut])
                        buf = buf[cut:]
                    with self._lock:
                        extra, self._inject = self._inject, []
                    for data in extra:
                        down.sendall(data)
            except OSError:
                pass
            finally:
                down.close()
                up.close()

    def close(self) -> None:
        self._stop = True
        self.srv.close()


def status(port: int, *more: str) -> dict:
    res = exo("status", "--json", "--connect", f"tcp/127.0.0.1:{port}", *more)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.splitlines()[0])


def forged_reply(angle: float) -> bytes:
    data = pack_mit_reply(CFG.can.right_motor_id, angle, 0.0, 0.0, 25.0, 0, CFG.can.limits())
    return f"< frame {CFG.can.master_id:03X} {time.time():.6f} {data.hex().upper()} >".encode()


@pytest.mark.slow
def test_a_spoofed_reply_clears_only_after_plausible_replies_and_garbage_is_one_counted_fault(tmp_path):
    can_port, zenoh_port = free_port(), free_port()
    folder = config_folder(tmp_path, can_port, zenoh_port, source=ROOT / "config", fault_reset_plausible_s=PLAUSIBLE_S)
    realtime = as_on_the_exo(folder)
    motors = Motors(folder, can_port, realtime=realtime, exo_command=Path(EXO))
    with socket.create_connection(("127.0.0.1", can_port)) as bad:  # a client that is no socketcand client
        bad.settimeout(5)
        assert bad.recv(16) == b"< hi >"
        bad.sendall(b"< open can0 >< rawmode >< send zz 8 ff >< send 001 8 1 2 3 4 5 6 7 999 >\xff\xfe< send 001 \xe9 >")
        time.sleep(0.3)
    proxy = Proxy(can_port)
    d = yaml.safe_load((folder / "exo.yaml").read_text())
    d["can"]["port"] = proxy.port
    (folder / "exo.yaml").write_text(yaml.safe_dump(d, sort_keys=False))
    daemon = ExoProc("daemon", "run", "--config", str(folder))
    ep = f"tcp/127.0.0.1:{zenoh_port}"
    try:
        wait_for(lambda: any(ln.startswith("exo daemon:") for ln in daemon.lines), 60, "the daemon to start")
        st = status(zenoh_port)
        assert {"state", "faults", "mode", "wearer", "table", "lease_holder", "laptop_present", "speed_mps", "cadence_steps_min"} <= set(st)
        assert st["table"]["speeds"], st  # the default table assists: the shipped rows

        t_spoofed = time.monotonic()
        proxy.inject(forged_reply(1.5))  # one spoofed reply: the right hip 1.5 rad away in a millisecond
        wait_for(
            lambda: any("implausible motor replies" in f["fault"] for f in status(zenoh_port)["faults"]), 30, "the spoofed reply's fault"
        )
        early = exo("assist", "reset", "--connect", ep)
        if time.monotonic() - t_spoofed < PLAUSIBLE_S:  # else a loaded machine took longer than the hold to get here
            assert early.returncode == 1, early.stdout + early.stderr
            assert "stays: implausible motor replies" in early.stderr and "safety.fault_reset_plausible_s" in early.stderr, early.stderr
            assert status(zenoh_port)["state"] == "fault"

        time.sleep(PLAUSIBLE_S)
        said = ""
        for _ in range(5):  # a transient stall of this busy machine may still hold at one reset: not the spoofed reply
            later = exo("assist", "reset", "--connect", ep)
            said += later.stdout
            assert "stays: implausible motor replies" not in later.stderr, later.stderr
            if later.returncode == 0:
                break
        assert later.returncode == 0, later.stdout + later.stderr
        assert "cleared: implausible motor replies" in said, said
        st = status(zenoh_port)  # off, unless this busy machine starved the motors again since
        assert not any("implausible" in f["fault"] for f in st["faults"]), st
        exo("assist", "reset", "--connect", ep)

        garbage = [b"< frame zz 1.0 00 >", b"\xff\xfe\xe9< frame 000 1.0 \xc3\xa9 >", b"< frame 000 nan 0102 >", b"< frame 000 1.0 0 >"]
        for i in range(400):  # 1600 malformed frames over about 2 s
            proxy.inject(garbage[i % len(garbage)])
            if i % 40 == 0:
                time.sleep(0.2)
        st = status(zenoh_port)
        bad = [f for f in st["faults"] if "malformed frames" in f["fault"]]
        assert st["state"] == "fault" and len(bad) == 1, st["faults"]  # one entry, however many frames
        assert len({f["fault"].split(" (")[0].split(":")[0] for f in st["faults"]}) == len(st["faults"]), st["faults"]
        time.sleep(0.5)
        text = exo("status", "--connect", f"tcp/127.0.0.1:{zenoh_port}")
        assert text.returncode == 0 and "FAULT" in text.stdout and "CAN interface sent malformed frames" in text.stdout, text.stdout
    finally:
        t0 = time.monotonic()
        rc = daemon.stop()
        took = time.monotonic() - t0
        proxy.close()
        motors.close()
    assert not any("Traceback" in ln for ln in motors.lines), motors.lines[-20:]
    assert sum(ln == "connected" for ln in motors.lines) >= 2, motors.lines[-20:]  # the garbage client, then the daemon
    out = daemon.text()
    assert rc == 0 and took < 30, (rc, took, out[-3000:])  # a prompt stop, on a loaded machine
    assert "Traceback" not in out, out[-3000:]
    assert len(out) < 30_000, f"{len(out)} characters of log"
    lines = out.splitlines()
    assert sum("exo.safety fault: implausible motor replies" in ln for ln in lines) == 1, out[-3000:]  # once, the later ones counted
    assert sum("malformed frames" in ln for ln in lines) <= 3, out[-3000:]
    assert any("fault reset: cleared" in ln and "stays in fault: implausible motor replies" in ln for ln in lines), out[-3000:]
    assert any("state off -> fault" in ln for ln in lines), out[-3000:]


class _Server:
    """A TCP server on a free port; :meth:`talk` runs for each connection, on its own thread."""

    def __init__(self) -> None:
        self.srv = socket.create_server(("127.0.0.1", 0))
        self.port = self.srv.getsockname()[1]
        self.conns: list[socket.socket] = []
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self) -> None:
        try:
            while True:
                conn, _ = self.srv.accept()
                self.conns.append(conn)
                threading.Thread(target=self._talk, args=(conn,), daemon=True).start()
        except OSError:
            pass

    def _talk(self, conn: socket.socket) -> None:
        try:
            self.talk(conn)
        except OSError:
            pass

    def talk(self, conn: socket.socket) -> None:
        raise NotImplementedError

    def close(self) -> None:
        self.srv.close()
        for c in self.conns:
            c.close()


class GarbageServer(_Server):
    """A socketcand server that greets as it should, then answers every frame with garbage."""

    GARBAGE = b"< frame zz 1.0 00 >\xff\xfe\xe9< frame 000 1.0 \xc3\xa9 >< frame 000 nan 0102 >"

    def talk(self, conn: socket.socket) -> None:
        conn.sendall(b"< hi >")
        got = b""
        for answer in (b"< open", b"< rawmode"):
            while answer not in got:
                got += conn.recv(256)
            conn.sendall(b"< ok >")
        while conn.recv(4096):
            conn.sendall(self.GARBAGE)


class QuietServer(_Server):
    """A TCP server that accepts and sends ``greeting`` (b"": nothing), then nothing more."""

    def __init__(self, greeting: bytes = b"") -> None:
        self.greeting = greeting
        super().__init__()

    def talk(self, conn: socket.socket) -> None:
        if self.greeting:
            conn.sendall(self.greeting)


@pytest.mark.slow
def test_servers_that_say_nothing_or_garbage_give_a_clear_error_within_the_timeout(tmp_path):
    servers = {
        "silent": QuietServer(),
        "greeting only": QuietServer(b"< hi >"),
        "garbage": QuietServer(b"\xff\xfe< hi \xe9>\x00"),
        "garbage frames": GarbageServer(),
    }
    try:
        for what, srv in servers.items():
            folder = config_folder(tmp_path / what.replace(" ", "-"), srv.port, free_port(), source=ROOT / "config")
            d = yaml.safe_load((folder / "exo.yaml").read_text())
            d["can"]["connect_timeout_s"] = 0.5
            (folder / "exo.yaml").write_text(yaml.safe_dump(d, sort_keys=False))
            zero = [["motors", "zero", "--yes"]] if what in ("silent", "garbage frames") else []
            for cmd in (["motors", "check"], *zero):
                t0 = time.monotonic()
                res = exo(*cmd, "--config", str(folder), timeout=40)
                took = time.monotonic() - t0
                assert res.returncode == 1 and took < 35, (what, cmd, res.returncode, took)  # 0.5 s waits, a loaded start-up
                said = res.stdout + res.stderr
                assert "Traceback" not in said and f"127.0.0.1:{srv.port} (can0)" in said, (what, said)
                if what == "garbage frames":
                    assert "malformed frame(s), latest '< frame 000 nan 0102 >'" in res.stdout and "no reply" in res.stdout, said
        # the daemon waiting on a silent server stops at SIGTERM at once (the wait is far longer)
        folder = config_folder(tmp_path / "run", servers["silent"].port, free_port(), source=ROOT / "config")
        d = yaml.safe_load((folder / "exo.yaml").read_text())
        d["can"]["connect_timeout_s"] = 30.0
        (folder / "exo.yaml").write_text(yaml.safe_dump(d, sort_keys=False))
        daemon = ExoProc("daemon", "run", "--config", str(folder))
        n = len(servers["silent"].conns)
        wait_for(lambda: len(servers["silent"].conns) > n, 30, "the daemon to connect")
        t0 = time.monotonic()
        daemon.p.send_signal(signal.SIGTERM)
        rc = daemon.p.wait(timeout=15)
        assert time.monotonic() - t0 < 10, daemon.text()  # at once: not after the 30 s the wait would take
        assert rc == 0 and "Traceback" not in daemon.text() and "stopped (SIGTERM) while opening" in daemon.text(), daemon.text()
    finally:
        for srv in servers.values():
            srv.close()

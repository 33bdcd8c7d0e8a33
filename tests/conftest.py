import socket
import threading
import time

import pytest

from daemon.assembly import build_daemon
from daemon.config_loader import build, to_dict
from daemon.network_node import DaemonNode
from daemon.settings import ExoConfig, load_exo_config, load_profile_table
from daemon.sim_walker import Treadmill


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def endpoint():
    return f"tcp/127.0.0.1:{free_port()}"


class RunningDaemon:
    """A daemon with its Zenoh node, its loop on a thread in simulated time (paced)."""

    def __init__(self, endpoint: str, table_path, pace: float = 8.0, **net) -> None:
        d = to_dict(load_exo_config())
        d["network"] |= {"listen": [endpoint]} | net
        self.cfg = build(ExoConfig, d)
        self.dm = build_daemon(self.cfg, load_profile_table(), Treadmill(1.0), pace=pace)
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


@pytest.fixture
def daemon(endpoint, tmp_path):
    table = tmp_path / "profiles.yaml"
    with RunningDaemon(endpoint, table) as d:
        yield d


def wait_for(cond, timeout: float = 20.0, what: str = "condition") -> None:
    """Poll ``cond`` until true; fail the test saying what did not happen."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")

"""Many exos through one router: ``exo status --all`` lists each, and ``exo bench fleet`` runs."""

import json
import subprocess
import threading
import time

import pytest

from exo_protocol import wire
from exo_protocol.fleet import Fleet, FleetRow, fleet_table
from exo_protocol.zenoh_session import open_zenoh
from tests.helpers import EXO, ExoProc, free_port, wait_for


def status(dev: str, faults: list[str] | None = None, wearer: str = "") -> wire.Status:
    return wire.Status(
        dev, "fault" if faults else "assist", faults or [], "table", None, "", 12, 1.05, 3.0, True, wearer=wearer, cycle_time=1.2
    )


@pytest.fixture
def router():
    port = free_port()
    proc = ExoProc("router", "--listen", f"tcp/127.0.0.1:{port}")
    wait_for(lambda: any("running" in line for line in proc.lines), 30.0, "the router running")
    yield f"tcp/127.0.0.1:{port}"
    proc.stop()


class Exo:
    """What an exo shows a router: its liveliness token and, if asked, a status 5 times a second."""

    def __init__(self, endpoint: str, dev: str, st: wire.Status | None) -> None:
        self.z = open_zenoh("client", None, [endpoint], False, 3000)
        k = wire.keys(dev)
        self.token = self.z.liveliness().declare_token(k.alive)
        self.stop = threading.Event()
        if st is not None:
            pub = self.z.declare_publisher(k.status)
            payload = wire.encode(st, validate=False)  # a forger's status is not checked before it is sent
            threading.Thread(target=lambda: [pub.put(payload) for _ in iter(lambda: self.stop.wait(0.2), True)], daemon=True).start()

    def close(self) -> None:
        self.stop.set()
        self.token.undeclare()
        self.z.close()


@pytest.mark.slow
def test_every_exo_the_router_knows_is_listed_with_its_state_and_link(router):
    exos = [
        Exo(router, "exo1", status("exo1", wearer="김민준")),
        Exo(router, "exo2", status("exo2", faults=["motor left silent for 12 ms"])),
        Exo(router, "exo3", None),  # alive, but its status does not come through
    ]
    try:
        res = subprocess.run([EXO, "status", "--all", "--connect", router, "--listen", "2"], capture_output=True, text=True, timeout=60)
        assert res.returncode == 0, res.stderr
        lines = res.stdout.splitlines()
        assert lines[0].split() == ["exo", "state", "faults", "speed", "cadence", "wearer", "link"]
        by = {line.split()[0]: line for line in lines[1:]}
        assert set(by) == {"exo1", "exo2", "exo3"}
        assert "ASSIST" in by["exo1"] and "1.05 m/s" in by["exo1"] and "100/min" in by["exo1"] and "김민준" in by["exo1"]
        assert "FAULT" in by["exo2"] and "1: motor left silent for 12 ms" in by["exo2"]
        assert "ALIVE" in by["exo3"] and "no status" in by["exo3"]
        js = subprocess.run(
            [EXO, "status", "--all", "--json", "--connect", router, "--listen", "2"], capture_output=True, text=True, timeout=60
        )
        rows = {r["device_id"]: r for r in json.loads(js.stdout)}
        assert rows["exo2"]["faults"] == ["motor left silent for 12 ms"] and rows["exo3"]["state"] is None
        assert 0 <= rows["exo1"]["link_age_s"] < 2.0
    finally:
        for e in exos:
            e.close()


@pytest.mark.slow
def test_with_no_exo_it_says_so_and_exits_3(router):
    res = subprocess.run([EXO, "status", "--all", "--connect", router, "--listen", "0.5"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 3 and "no exo heard" in res.stderr and "Traceback" not in res.stderr
    bad = subprocess.run([EXO, "status", "--all", "--listen", "-1"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--listen" in bad.stderr


def test_an_exo_gone_reads_offline_with_its_last_state():
    st = status("exo9")
    text = fleet_table([FleetRow("exo9", False, st, 12.34), FleetRow("exo10", False, None, None)])
    assert "OFFLINE (assist)" in text and "12.3 s ago" in text and "GONE" in text
    assert Fleet().rows() == []


@pytest.mark.slow
def test_bench_fleet_runs_through_two_joined_routers_and_loses_nothing_as_a_process(tmp_path):
    out = tmp_path / "fleet.json"
    cmd = [EXO, "bench", "fleet", "--exos", "3", "--routers", "2", "--rates", "remote", "--seconds", "2", "--json", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    (r,) = json.loads(out.read_text())
    assert r["routers"] == 2 and len(r["router_cpu_pct"]) == 2
    assert r["sent_total"] > 0 and r["lost_total"] == 0 and r["latency_p50_ms"] > 0
    bad = subprocess.run([EXO, "bench", "fleet", "--routers", "3"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--routers" in bad.stderr


@pytest.mark.slow
def test_forged_statuses_are_not_listed_and_nothing_printed_moves_the_terminal(router):
    """A status on another exo's key, keys that are no device id, and control characters in what
    a status says: the table lists the real exo alone, printable, with no negative cadence."""
    odd = status("exo1", faults=["\x1b[2Jmotor\x07"], wearer="")
    odd = wire.Status(**{**odd.__dict__, "cycle_time": -0.001, "label": "x"})
    exos = [
        Exo(router, "exo1", odd),
        Exo(router, "exo2", status("exo1")),  # exo1's status, on exo2's key
        Exo(router, "evil\x1b[31m", status("evil\x1b[31m")),  # encoded unchecked, as a forger does
        Exo(router, "évil ü", status("évil ü")),
    ]
    try:
        res = subprocess.run([EXO, "status", "--all", "--connect", router, "--listen", "2"], capture_output=True, text=True, timeout=60)
        assert res.returncode == 0, res.stderr
        lines = res.stdout.splitlines()
        assert all(line.isprintable() for line in lines), lines
        by = {line.split()[0]: line for line in lines[1:]}
        assert set(by) == {"exo1", "exo2"}, lines  # exo2 is alive, its status not believed
        assert "no status" in by["exo2"] and "FAULT" in by["exo1"] and "motor" in by["exo1"]
        assert "/min" not in by["exo1"]  # a negative gait cycle is no cadence
    finally:
        for e in exos:
            e.close()


def test_a_flood_of_made_up_exos_fills_no_more_than_the_bound_and_gone_exos_are_forgotten(router):
    from exo_protocol.fleet import FORGET_S, MAX_EXOS

    fleet = Fleet()
    listener = open_zenoh("client", None, [router], False, 3000)
    flooder = open_zenoh("client", None, [router], False, 3000)
    try:
        decl = fleet.listen(listener)
        pub = flooder.declare_publisher("exo/x/status")  # routes declared before the flood
        wait_for(lambda: pub.matching_status.matching, 30, "the listener's subscription to reach the flooder")
        n = MAX_EXOS + 50
        for i in range(n):
            flooder.put(f"exo/fake{i}/status", wire.encode(status(f"fake{i}")))
        wait_for(lambda: len(fleet.rows()) + fleet.refused >= n, what="every forged status heard")
        assert len(fleet.rows()) == MAX_EXOS and fleet.refused == 50
        assert [r.device_id for r in fleet.rows(now=time.monotonic() + FORGET_S + 1)] == []  # none alive, none heard for 10 min
        pub.undeclare()
        for d in decl:
            d.undeclare()
    finally:
        flooder.close()
        listener.close()

"""An outdoor walk monitored over a thin mobile link: the exo a Zenoh client of ``exo router``
through the link emulator, a remote viewer on the router's far side (``exo bench remote``,
run as a process)."""

import json
import subprocess

import pytest

from tests.helpers import EXO


@pytest.mark.slow
def test_over_a_saturated_thin_link_the_estop_is_answered_and_an_outage_and_a_router_restart_are_survived(tmp_path):
    """The viewer asks for the full-rate stream, more than the 256 kbit/s uplink carries: the
    e-stop is still answered within its query's 10 s and its FAULT still reaches the viewer,
    though both wait in the link's queue (the remote stream is what keeps them quick). Then
    the link is cut for 6 s: the exo walks on with nobody hearing it, the viewer sees it gone
    (its liveliness token), and status flows again once the link is back, with nothing
    restarted. Last the router itself restarts: status flows again with
    neither the exo nor the viewer restarted."""
    out = tmp_path / "remote.json"
    cmd = [
        EXO,
        "bench",
        "remote",
        "--links",
        "150ms-256k",
        "--stream",
        "full",
        "--seconds",
        "2",
        "--estops",
        "1",
        "--outage",
        "12",
        "--router-restart",
    ]
    res = subprocess.run([*cmd, "--json", str(out)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "150ms-256k" in res.stdout and "outage:" in res.stdout
    (r,) = json.loads(out.read_text())
    assert r["up_Bps"] > 10 * 1024  # the full stream fills the link: the condition this test is about
    assert len(r["estop_reply_s"]) == 1 and len(r["estop_banner_s"]) == 1
    o = r["outage"]
    # assisting (or in a fault a late motor reply on a loaded machine can raise: it walks on either way)
    assert o["state_before"] in ("assist", "fault")
    assert o["viewer_saw_offline_after_s"] is not None and o["viewer_saw_offline_after_s"] < 12.0
    assert o["status_again_after_s"] is not None
    assert o["strides_during"] > 0  # it walked (and counted strides) while nobody could hear it
    assert o["router_restart_status_again_s"] is not None


def test_bench_remote_refuses_an_unknown_link():
    res = subprocess.run([EXO, "bench", "remote", "--links", "moon"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "unknown link 'moon'" in res.stderr

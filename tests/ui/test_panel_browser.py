"""The viser panel driven in a real headless Chromium (Debian chromium + playwright)."""

import shutil
import threading
from pathlib import Path

import pytest
from playwright import sync_api as playwright

from bench.panel_browsers import CHROMIUM_FLAGS as FLAGS
from pbbo.session.runner import SessionRunner
from pbbo.session.service import ServiceSettings, SessionService, SessionStopped
from pbbo.session.store import SessionStore
from tests.helpers import free_port, needs, small_config, wait_for
from ui.panel import Panel, PanelSettings, PortBusy

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
pytestmark = needs("chromium")
ARTIFACTS = Path(__file__).resolve().parents[2] / "runs" / "test-artifacts"


@pytest.fixture
def panel(daemon, endpoint):
    s = PanelSettings(connect=(endpoint,), port=free_port(), observer_port=free_port(), update_hz=20)
    with Panel(s) as p:
        yield p


@pytest.fixture
def browser():
    with playwright.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        yield b
        b.close()


def _run(svc):
    try:
        svc.run()
    except SessionStopped:
        pass


def test_panel_live_vote_and_read_only_observer(daemon, endpoint, panel, browser, tmp_path):
    db = tmp_path / "s.db"
    with SessionStore(db) as store:
        runner = SessionRunner.create(store, "wearer", 1.0, small_config(2, 0), seed=3)
        with SessionService(runner, ServiceSettings(connect=[endpoint], strides_per_trial=1)) as svc:
            th = threading.Thread(target=_run, args=(svc,), daemon=True)
            th.start()
            page = browser.new_page(viewport={"width": 1300, "height": 1100})
            page.goto(panel.urls[0])
            page.get_by_text("exo-pbbo panel").wait_for(timeout=20_000)
            # The live plot receives data: telemetry flows and the status text shows the daemon state.
            page.get_by_text("state").first.wait_for(timeout=20_000)
            wait_for(lambda: panel.data.samples_received > 100, what="telemetry in the panel")
            n0 = panel.updates
            wait_for(lambda: panel.updates > n0 + 5, what="plot updates pushed")
            assert page.locator("canvas").count() >= 3  # the uPlot charts are drawn
            page.get_by_role("tab", name="Session").click()
            wait_for(lambda: svc.phase == "vote", timeout=60, what="the first vote")
            button = page.get_by_role("button", name="Prefer A")
            wait_for(lambda: button.is_enabled(), what="Prefer A enabled")
            ARTIFACTS.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "panel-session.png"), full_page=True)
            button.click()
            wait_for(lambda: store.count_votes(runner.session_id) == 1, what="the vote in the session store")
            page.get_by_text("Vote stored").wait_for(timeout=10_000)
            assert store.votes(runner.session_id)[0].pref == 1  # "Prefer A"
            page.get_by_role("tab", name="Live").click()
            page.screenshot(path=str(ARTIFACTS / "panel-live.png"), full_page=True)

            observer = browser.new_page(viewport={"width": 1300, "height": 1100})
            observer.goto(panel.urls[1])
            observer.get_by_text("read-only").wait_for(timeout=20_000)
            observer.get_by_role("tab", name="Session").click()
            observer.get_by_text("Session").first.wait_for()
            for name in ("Prefer A", "Prefer B", "No preference", "Try A again", "E-STOP", "Reset fault"):
                assert observer.get_by_role("button", name=name).count() == 0
            observer.screenshot(path=str(ARTIFACTS / "observer.png"), full_page=True)
            svc.close()
    assert (ARTIFACTS / "panel-session.png").stat().st_size > 10_000


def test_estop_button_stops_the_exo(daemon, panel, browser):
    page = browser.new_page()
    page.goto(panel.urls[0])
    page.get_by_role("button", name="E-STOP").click()
    wait_for(lambda: daemon.dm.loop.supervisor.state.value == "fault", what="fault after the e-stop button")
    assert any("panel e-stop button" in f for f in daemon.dm.loop.supervisor.faults)
    page.get_by_text("E-stop sent").wait_for(timeout=10_000)


def test_busy_port_is_an_error(endpoint):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(PortBusy, match=f"port {port} is busy"):
            Panel(PanelSettings(connect=(endpoint,), port=port, observer_port=None)).start()


def test_bench_browsers_helper_counts_updates_on_both_views(panel):
    """The panel bench's browser side, as the bench runs it: a process of its own."""
    import json
    import subprocess
    import sys

    ports = [str(u.rsplit(":", 1)[1].strip("/")) for u in panel.urls]
    cmd = [sys.executable, "-m", "bench.panel_browsers", "--ports", *ports, "--seconds", "2", "--settle-s", "3", "--chromium", CHROMIUM]
    pushed_before = panel.updates
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    pushed = panel.updates - pushed_before
    lines = out.stdout.strip().splitlines()
    assert out.returncode == 0 and lines[0] == "measuring", out.stderr
    got = json.loads(lines[1])
    rates = got["rates"]
    # Both views receive live updates; what is counted is updates, not websocket messages,
    # so a page never counts more than the panel pushed while it was open (a loaded page may
    # count a backlog late, so the rate over 2 s alone can exceed the 20 Hz cap).
    assert len(rates) == 2 and all(r > 2.0 for r in rates), rates
    assert all(r * 2.0 <= pushed * 1.05 for r in rates), (rates, pushed)
    assert got["browser_cpu_s"] > 0.0  # the browsers' processes were found and measured
    assert 0.0 < got["cpu_per_update_s"] < got["browser_cpu_s"]

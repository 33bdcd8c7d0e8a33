"""The viser panel driven in a real headless Chromium (Debian chromium + playwright)."""

import threading

import pytest
from playwright.sync_api import TimeoutError as PlaywrightTimeout

from exo_panel.panel import Panel, PanelSettings, PortBusy
from exo_pbbo.session.runner import SessionRunner
from exo_pbbo.session.service import ServiceSettings, SessionService, SessionStopped
from exo_pbbo.session.store import SessionStore
from exo_protocol import wire
from exo_protocol.zenoh_session import ask
from tests.helpers import RunningDaemon, free_port, needs, small_config, wait_for
from tests.panel.conftest import ARTIFACTS, CHROMIUM, banner_kinds, banner_text, open_page, shot, wait_banner

pytestmark = needs("chromium")


def _panel(endpoint, **kw):
    return Panel(PanelSettings(connect=(endpoint,), port=free_port(), observer_port=free_port(), **kw))


@pytest.fixture
def animated_panel(daemon, endpoint):
    """The 3D scene posed at every update, 20 a second."""
    with _panel(endpoint, update_hz=20) as p:
        yield p


@pytest.fixture
def panel(daemon, endpoint):
    """The 3D pose once a second (see tests/ui/conftest.py), updates 10 a second."""
    with _panel(endpoint, update_hz=10, scene_hz=1.0) as p:
        yield p


def _run(svc):
    try:
        svc.run()
    except SessionStopped:
        pass


@pytest.mark.slow
def test_panel_live_vote_and_read_only_observer(daemon, endpoint, animated_panel, browser, tmp_path):
    panel = animated_panel
    db = tmp_path / "s.db"
    with SessionStore(db) as store:
        runner = SessionRunner.create(store, "Ana Müller", 1.0, small_config(2, 0), seed=3)
        with SessionService(runner, ServiceSettings(connect=[endpoint], strides_per_trial=1)) as svc:
            th = threading.Thread(target=_run, args=(svc,), daemon=True)
            th.start()
            page = open_page(browser, panel.urls[0])
            page.get_by_text("exo-pbbo panel").wait_for(timeout=60_000)
            # Telemetry flows: the big numbers and the plots are live, the scene moves.
            wait_banner(page, "assist")
            wait_for(lambda: panel.data.samples_received > 100, what="telemetry in the panel")
            n0 = panel.updates
            wait_for(lambda: panel.updates > n0 + 5, what="plot updates pushed")
            speed = page.locator('[data-tile="speed"] .v')
            wait_for(lambda: speed.inner_text() not in ("", "–"), what="the walking speed")
            assert 0.5 < float(speed.inner_text()) < 1.5
            assert page.locator("canvas").count() >= 4  # the 3D scene and the uPlot charts
            wait_for(lambda: svc.phase == "vote", timeout=60, what="the first vote")
            button = page.get_by_role("button", name="Prefer A", exact=True)
            wait_for(lambda: button.is_enabled(), what="Prefer A enabled once both options were walked")
            page.get_by_text("Which felt better?", exact=True).wait_for(timeout=60_000)
            shot(page, "session-vote")
            button.click()
            wait_for(lambda: store.count_votes(runner.session_id) == 1, what="the vote in the session store")
            page.get_by_text("Vote stored").first.wait_for(timeout=60_000)
            assert store.votes(runner.session_id)[0].pref == 1  # "Prefer A"

            observer = open_page(browser, panel.urls[1])
            observer.get_by_text("read-only").wait_for(timeout=60_000)
            wait_banner(observer, "assist")
            observer.get_by_text("Session 1").first.wait_for(timeout=60_000)
            for name in ("Prefer A", "Prefer B", "No preference", "Try A again", "E-STOP", "Reset fault", "Assist on", "Save row"):
                assert observer.get_by_role("button", name=name).count() == 0, name
            shot(observer, "observer")
            svc.stop()  # the session ends at its next wait and lets the exo go
            th.join(timeout=20)
        # Closing, the service says the session ended (before its end: votes kept), and the
        # panel lets go of its banners: neither service gone nor laptop lost.
        wait_for(lambda: panel.data.session is not None and panel.data.session.phase == "stopped", what="the session's end on the wire")
        assert "1 votes stored" in panel.data.session.message
        try:
            # a page starved of CPU beside another worker's test applies its backlog of plot updates first
            page.get_by_text("Session stopped", exact=True).wait_for(timeout=60_000)
        except PlaywrightTimeout:  # what the panel sent and what the page shows, to tell a slow page from a wrong one
            sent = panel.views[0]._sent.get("session", "")
            shown = page.locator(".exo-session").first.inner_text(timeout=30_000)
            raise AssertionError(f"no 'Session stopped' on the page: the panel sent {sent!r}; the page shows {shown!r}") from None
        wait_for(lambda: not panel.data.service.present, what="the service's token gone")
        wait_for(lambda: panel.situation is not None and not panel.situation.session_active, what="no session under way")
        assert not {"service_gone", "laptop_lost"} & set(panel.situation.kinds), panel.situation.kinds
    assert (ARTIFACTS / "panel-session-vote.png").stat().st_size > 10_000


@pytest.mark.slow
def test_estop_button_stops_the_exo_and_the_banner_says_so(daemon, panel, browser):
    page = open_page(browser, panel.urls[0])
    wait_banner(page, "assist")
    page.get_by_role("button", name="E-STOP").click()
    wait_for(lambda: daemon.dm.loop.supervisor.state.value == "fault", what="fault after the e-stop button")
    assert any("panel e-stop button" in f for f in daemon.dm.loop.supervisor.faults)
    page.get_by_text("E-stop sent").first.wait_for(timeout=60_000)
    wait_banner(page, "estop")
    assert "e-stop: panel e-stop button (from panel)" in banner_text(page, "estop")
    page.get_by_role("tab", name="Exo").click()
    page.get_by_role("button", name="Reset fault", exact=True).click()
    wait_for(lambda: daemon.dm.loop.supervisor.state.value == "off", what="the fault reset")
    wait_banner(page, "off")
    page.locator('.exo-result[data-ok="true"]', has_text="The daemon is now off").wait_for(timeout=30_000)  # its next status
    page.get_by_role("button", name="Assist on", exact=True).click()
    wait_for(lambda: daemon.dm.loop.supervisor.state.value == "assist", what="assistance on again")
    wait_banner(page, "assist")


@pytest.mark.slow
def test_a_table_row_is_checked_by_the_daemons_own_rules(daemon, panel, browser):
    page = open_page(browser, panel.urls[0])
    page.get_by_role("tab", name="Profiles").click()
    view = panel.views[0]
    wait_for(lambda: panel.data.table is not None, what="the daemon's table")
    n_rows = len(panel.data.table.rows)
    page.locator(f'[id="{view.row_speed._impl.uuid}"]').fill("5")
    wait_for(lambda: view.row_speed.value == 5.0, what="the typed speed at the panel")
    page.get_by_role("button", name="Save row", exact=True).click()
    refused = page.locator('.exo-result[data-ok="false"]')
    refused.wait_for(timeout=60_000)
    assert "Refused by the daemon" in refused.inner_text() and "2.5" in refused.inner_text(), refused.inner_text()  # its words
    assert len(daemon.dm.profile.table) == n_rows  # nothing changed
    shot(page, "profile-refused-by-daemon")
    page.locator(f'[id="{view.row_speed._impl.uuid}"]').fill("1.2")
    wait_for(lambda: view.row_speed.value == 1.2, what="the typed speed at the panel")
    page.get_by_role("button", name="Save row", exact=True).click()
    page.locator('.exo-result[data-ok="true"]', has_text="Saved the 1.20 m/s row").wait_for(timeout=60_000)
    assert any(abs(r.speed_mps - 1.2) < 1e-9 for r in daemon.dm.profile.table.rows)
    page.get_by_text(f"{n_rows + 1} speeds").wait_for(timeout=60_000)


def _ask(panel, key: str, msg: wire.Message) -> wire.Message:
    """A command from another laptop (the panel's own Zenoh session stands in for it)."""
    return wire.decode(ask(panel.session, getattr(panel.keys, key), wire.encode(msg), 5.0))


@pytest.mark.slow
def test_select_a_wearer_and_delete_a_row_on_the_daemon(daemon, panel, browser):
    params = wire.Profile(15.0, 6.0, 35.0, 1.0, 65.0, -9.0)
    for speed in (0.8, 1.2):
        assert _ask(panel, "table", wire.TableSet(wearer="Ольга", speed_mps=speed, params=params)).ok
    page = open_page(browser, panel.urls[0])
    page.get_by_role("tab", name="Exo").click()
    view = panel.views[0]
    wait_for(lambda: "Ольга" in view.wearer_pick.options, what="the daemon's wearers in the dropdown")
    page.locator(f'[id="{view.wearer_pick._impl.uuid}"]').click()
    page.get_by_role("option", name="Ольга", exact=True).click()
    page.get_by_role("button", name="Select this wearer", exact=True).click()
    wait_for(lambda: daemon.node.commands.tables.selected == "Ольга", what="the daemon's selected wearer")
    page.locator(".exo-result", has_text="Selected: Ольга").wait_for(timeout=60_000)
    wait_banner(page, "assist")
    # The banner follows the daemon's telemetry, which names the new table a moment after the reply.
    page.locator('.exo-banner[data-kind="assist"]', has_text="with Ольга's table").wait_for(timeout=60_000)
    page.get_by_role("tab", name="Profiles").click()
    page.get_by_text("Profiles of Ольга (the selected wearer): 2 speeds").wait_for(timeout=60_000)
    for _ in range(3):  # a pick made while the daemon's table is being re-sent can be undone by it: pick again
        page.locator(f'[id="{view.row_pick._impl.uuid}"]').click()
        page.get_by_role("option", name="1.20 m/s", exact=True).click()
        try:
            wait_for(lambda: view.row_pick.value == "1.20 m/s", timeout=5, what="the row picked")
            break
        except AssertionError:
            continue
    page.get_by_role("button", name="Delete row", exact=True).click()
    page.get_by_text("Profiles of Ольга (the selected wearer): 1 speed").wait_for(timeout=60_000)
    assert [r.speed_mps for r in daemon.node.commands.tables.table_for("Ольга").rows] == [0.8]
    # Gone meanwhile (deleted elsewhere): the form lets go of it, nothing to delete.
    assert _ask(panel, "table", wire.TableSet(wearer="Ольга", delete_speed_mps=0.8)).ok
    page.get_by_text("Profiles of Ольга (the selected wearer): 0 speeds").wait_for(timeout=60_000)
    assert page.get_by_role("button", name="Delete row", exact=True).is_disabled()


@pytest.mark.slow
def test_another_holders_lease_on_the_daemon_turns_changes_off_with_its_name_but_never_no_torque(daemon, panel, browser):
    got = _ask(panel, "lease", wire.LeaseRequest(op="acquire", holder="laptop-9 (pid 31)", wearer="Ana", session_id=4))
    assert got.ok, got
    token, stop = got.detail["token"], threading.Event()

    def renew() -> None:  # as the holder does while its session runs
        while not stop.wait(1.0):
            _ask(panel, "lease", wire.LeaseRequest(op="renew", holder="laptop-9 (pid 31)", token=token))

    renewer = threading.Thread(target=renew, daemon=True)
    renewer.start()
    try:
        _lease_held(daemon, panel, browser)
    finally:
        stop.set()
        renewer.join(timeout=10)


def _lease_held(daemon, panel, browser) -> None:
    page = open_page(browser, panel.urls[0])
    wait_banner(page, "lease")
    assert "Session 4 holds the exo" in banner_text(page, "lease") and "laptop-9 (pid 31), for Ana" in banner_text(page, "lease")
    page.get_by_role("tab", name="Exo").click()
    for name in ("Wearer's table", "Transparent (zero interaction torque)", "Select this wearer"):
        assert page.get_by_role("button", name=name, exact=True).is_disabled(), name
    page.get_by_text("Profile: session 4 (laptop-9 (pid 31)) holds the exo: the daemon takes changes only from it").wait_for(timeout=60_000)
    shot(page, "lease-real-daemon")
    page.get_by_role("button", name="Profile off", exact=True).click()  # no torque: never refused
    wait_for(lambda: daemon.dm.profile.mode == "off", what="the profile off despite the lease")
    page.locator('.exo-result[data-ok="true"]', has_text="Profile now: off").wait_for(timeout=60_000)


@pytest.mark.slow
def test_the_panel_says_offline_when_the_daemon_stops_and_recovers_when_it_is_back(endpoint, browser, tmp_path):
    s = PanelSettings(connect=(endpoint,), port=free_port(), observer_port=None, update_hz=10, scene_hz=1.0)
    daemon = RunningDaemon(endpoint, tmp_path / "profiles.yaml").__enter__()
    try:
        with Panel(s) as p:
            page = open_page(browser, p.urls[0])
            wait_banner(page, "assist")
            daemon.__exit__(None, None, None)
            daemon = None
            wait_banner(page, "offline")
            assert "The daemon's presence went away" in banner_text(page, "offline")
            wait_for(lambda: "exo-stale" in (page.locator('[data-tile="speed"]').get_attribute("class") or ""), what="the speed grey")
            shot(page, "offline-real-daemon")
            daemon = RunningDaemon(endpoint, tmp_path / "profiles.yaml").__enter__()
            wait_banner(page, "assist", timeout=60)  # zenoh reconnects by itself
            assert "offline" not in banner_kinds(page)
    finally:
        if daemon is not None:
            daemon.__exit__(None, None, None)


def test_busy_port_is_an_error(endpoint):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(PortBusy, match=f"port {port} is busy"):
            Panel(PanelSettings(connect=(endpoint,), port=port, observer_port=None)).start()


@pytest.mark.slow
def test_bench_browsers_helper_counts_updates_on_both_views(animated_panel):
    """The panel bench's browser side, as the bench runs it: a process of its own."""
    panel = animated_panel
    import json
    import subprocess
    import sys

    ports = [str(u.rsplit(":", 1)[1].strip("/")) for u in panel.urls]
    cmd = [sys.executable, "-m", "exo_bench.panel_browsers", "--ports", *ports, "--seconds", "4", "--settle-s", "3", "--chromium", CHROMIUM,
           "--viewport", "800x600"]  # fmt: skip
    pushed_before = panel.updates
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    pushed = panel.updates - pushed_before
    lines = out.stdout.strip().splitlines()
    assert out.returncode == 0 and lines[0] == "measuring", out.stderr
    got = json.loads(lines[1])
    rates = got["rates"]
    # Both views receive live updates; what is counted is updates, not websocket messages,
    # so a page never counts more than the panel pushed while it was open (a loaded page may
    # count a backlog late, so the rate over 4 s alone can exceed the 20 Hz cap). The pages are
    # small: two 3D scenes drawn in software at full HD can starve a renderer for seconds on a
    # loaded 2-core machine, which is the bench's figure to print, not this test's to fail on.
    assert len(rates) == 2 and all(r > 1.0 for r in rates), (rates, pushed, out.stderr[-2000:])
    assert len(got["scene_rates"]) == 2 and all(r > 1.0 for r in got["scene_rates"]), got  # the 3D scene moves too
    assert all(r * 4.0 <= pushed * 1.05 for r in rates), (rates, pushed)
    assert got["browser_cpu_s"] > 0.0  # the browsers' processes were found and measured
    assert 0.0 < got["cpu_per_update_s"] < got["browser_cpu_s"]

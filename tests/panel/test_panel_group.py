"""A group walk on the panel: every exo it hears of in the Group tab, and opening another one.

The pure part (the table's HTML) is checked directly; the rest in Chromium against two
scripted exos on their own Zenoh endpoints, the panel connected to both.
"""

import time

import pytest

from exo_panel import render
from exo_panel.panel import Panel, PanelSettings
from exo_panel.view import OFFSCREEN
from exo_protocol import wire
from exo_protocol.fleet import FleetRow
from tests.helpers import free_port, needs, wait_for
from tests.panel.conftest import TABLE, open_page, shot, wait_banner
from tests.panel.scripted import ScriptedExo, base_status


def _row(dev: str, alive: bool = True, age: float | None = 0.3, **kw: object) -> FleetRow:
    return FleetRow(dev, alive, base_status(device_id=dev, **kw), age)


def test_the_group_table_marks_the_open_exo_and_says_offline_with_the_age():
    rows = [
        _row("exo1", speed=1.02, wearer="山田 花子"),
        _row("exo2", state="fault", faults=["motor left silent for 12 ms"], speed=None),
        _row("exo3", alive=False, age=75.0),
        FleetRow("exo4", True, None, None),
    ]
    html = render.fleet(rows, "exo2")
    assert html.count("<tr ") == 4
    assert 'class="open" data-exo="exo2"' in html and 'class="" data-exo="exo1"' in html
    assert '<td class="fault">motor left silent for 12 ms</td>' in html
    assert "1.02 m/s" in html and "山田 花子" in html
    assert "OFFLINE (last assist)" in html and "1 min 15 s ago" in html  # exo3: token gone, last heard 75 s ago
    assert 'class="gone" data-exo="exo3"' in html
    assert "ALIVE, no status" in html
    assert html.count(">live<") == 2  # exo1 and exo2 heard 0.3 s ago: no age that changes at every tick
    stale = render.fleet([_row("exo1", age=9.0)], "exo1")  # token there, status silent for 9 s: offline too
    assert "OFFLINE (last assist)" in stale and 'class="open gone"' in stale
    assert render.fleet([], "exo1").startswith("<div>No exo heard")


def test_the_group_table_escapes_what_the_network_says():
    html = render.fleet([_row("exo1", wearer="<img src=x onerror=alert(1)>", faults=["<b>x</b>"], state="fault")], "exo1")
    assert "<img" not in html and "&lt;img src=x" in html and "&lt;b&gt;x&lt;/b&gt;" in html


def test_opening_an_impossible_exo_id_is_refused_and_changes_nothing(endpoint):
    s = PanelSettings(connect=(endpoint,), port=free_port(), observer_port=None, update_hz=5)
    with Panel(s) as p:
        for bad in ("*", "a/b", "", "exo 1", "x" * 200):
            with pytest.raises(ValueError, match="exo id"):
                p.open_exo(bad)
        assert p.s.device_id == "exo1" and p.keys.status == "exo/exo1/status"
        assert p.open_exo("exo1") == "exo1 is already open"


def _pick(page, handle, option: str) -> None:
    page.locator(f'[id="{handle._impl.uuid}"]').click()
    page.get_by_role("option", name=option, exact=True).click()


@pytest.mark.slow
@needs("chromium")
def test_the_panel_lists_every_exo_and_opens_another_whose_e_stop_then_reaches_it(browser):
    first, second = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    with ScriptedExo(first) as exo1, ScriptedExo(second, device_id="exo2") as exo2:
        exo1.table_msg = TABLE
        exo1.start_daemon(wearer=TABLE.wearer)
        exo2.start_daemon(device_id="exo2", wearer="Ana Müller", speed=0.81, state="fault", faults=["motor right too hot: 81 °C"])
        s = PanelSettings(connect=(first, second), port=free_port(), observer_port=free_port(), update_hz=10, scene_hz=1.0)
        with Panel(s) as panel:
            wait_for(lambda: {r.device_id for r in panel.fleet.rows()} == {"exo1", "exo2"}, what="both exos in the panel's group")
            page = open_page(browser, panel.urls[0])
            watcher = open_page(browser, panel.urls[1])
            wait_banner(page, "assist")
            page.get_by_role("tab", name="Group").click()
            row2 = page.locator('.exo-fleet tr[data-exo="exo2"]')
            row2.wait_for(timeout=60_000)
            assert "FAULT" in row2.inner_text() and "motor right too hot" in row2.inner_text() and "0.81 m/s" in row2.inner_text()
            assert page.locator('.exo-fleet tr[data-exo="exo1"]').get_attribute("class") == "open"
            _pick(page, panel.views[0].exo_pick, "exo2")
            page.get_by_role("button", name="Open this exo", exact=True).click()
            page.locator(".exo-result", has_text="Opened exo2").wait_for(timeout=60_000)
            wait_banner(page, "fault")  # exo2's state, not exo1's
            page.locator('[data-exo-open="exo2"]').wait_for(timeout=60_000)
            wait_for(lambda: page.locator('.exo-fleet tr[data-exo="exo2"]').get_attribute("class") == "open", what="exo2 marked open")
            shot(page, "group-opened")
            # The e-stop now goes to exo2, and only there.
            page.get_by_role("button", name="E-STOP").click()
            assert exo2.wait_for("estop").source == "panel"
            page.locator(".exo-result", has_text="E-stop sent to exo2").wait_for(timeout=60_000)
            assert exo1.received["estop"] == []
            # The observer follows the panel's choice and has no way to choose.
            watcher.get_by_role("tab", name="Group").click()
            watcher.locator('[data-exo-open="exo2"]').wait_for(timeout=60_000)
            assert watcher.get_by_role("button", name="Open this exo").count() == 0
            # exo1 goes away: its row says so, with the age.
            exo1.stop_daemon()
            gone = page.locator('.exo-fleet tr[data-exo="exo1"]')
            wait_for(lambda: "OFFLINE" in gone.inner_text(), timeout=15, what="exo1 offline in the group")
            assert gone.get_attribute("class") == "gone"


def test_opening_another_exo_forgets_the_last_ones_curves_and_a_status_naming_another_exo_is_ignored(endpoint):
    with ScriptedExo(endpoint) as exo1:
        exo1.table_msg = TABLE
        exo1.start_daemon(wearer=TABLE.wearer)
        s = PanelSettings(connect=(endpoint,), port=free_port(), observer_port=free_port(), update_hz=10, scene_hz=1.0)
        with Panel(s) as p:
            wait_for(lambda: p.data.status is not None, what="exo1's status")
            exo1.table(TABLE)  # published again now that the panel listens
            wait_for(lambda: p.data.table is not None, what="exo1's table")
            view = p.views[0]
            wait_for(lambda: (view.torque["l"].data[1] > OFFSCREEN).any(), what="exo1's torque drawn")
            wait_for(lambda: (view.table_plot.data[1] > OFFSCREEN).any(), what="exo1's table drawn")
            p.open_exo("exo2")  # not there at all
            for v in p.views:
                assert (v.torque["l"].data[1] == OFFSCREEN).all() and (v.profile_plot.data[1] == OFFSCREEN).all()
                wait_for(lambda v=v: (v.table_plot.data[1] == OFFSCREEN).all(), what="exo1's table no longer drawn")
            exo1.status()  # exo1 goes on publishing on its own key: not exo2's
            exo1.z.put("exo/exo2/status", wire.encode(base_status()))  # a status naming exo1 on exo2's key
            time.sleep(1.0)  # time for either to arrive (neither may be kept)
            with p.data.lock:
                assert p.data.status is None and p.data.table is None and p.data.samples_received == 0

"""Each state the panel must make unmistakable, driven in Chromium against a scripted daemon and service.

Every test leaves a screenshot per state in ``runs/test-artifacts/panel-<state>.png``.
"""

import re

import pytest

from exo_protocol import wire
from tests.helpers import needs, wait_for
from tests.panel.conftest import DRAWN_JS, banner_kinds, banner_text, open_page, shot, wait_banner
from tests.panel.scripted import base_session

pytestmark = needs("chromium")

# Two different CJK characters drawn in the page's own font: with no CJK font both come out as
# the same empty box ("tofu"), with one they differ.
GLYPHS_DIFFER_JS = """
(sel) => {
  const el = document.querySelector(sel);
  const font = getComputedStyle(el).fontFamily;
  const draw = (ch) => {
    const c = document.createElement("canvas"); c.width = 64; c.height = 64;
    const g = c.getContext("2d"); g.fillStyle = "#fff"; g.fillRect(0, 0, 64, 64);
    g.fillStyle = "#000"; g.font = `48px ${font}`; g.fillText(ch, 4, 52);
    return Array.from(g.getImageData(0, 0, 64, 64).data).join(",");
  };
  return draw("山") !== draw("川") && draw("山") !== draw("\\u{10FFFD}");
}
"""


def _disabled(page, name: str) -> bool:
    return page.get_by_role("button", name=name, exact=True).is_disabled()


@pytest.mark.slow
def test_assisting_with_a_session_big_numbers_progress_heart_rate_countdown_and_cjk(scripted, scripted_panel, browser):
    scripted.put("session_state", base_session())
    page = open_page(browser, scripted_panel.urls[0])
    wait_banner(page, "assist")
    assert banner_kinds(page) == ["assist"]
    assert "with 山田 花子's table at 1.02 m/s" in banner_text(page, "assist")
    page.get_by_text("Walking with B").wait_for(timeout=60_000)
    speed = page.locator('[data-tile="speed"] .v')
    wait_for(lambda: speed.inner_text() == "1.02", what="the speed as a big number")
    assert page.locator('[data-tile="cadence"] .v').inner_text() == "109"  # 120 / 1.1 s cycle
    assert page.get_by_text("Comparison 4 of 25").is_visible()
    assert page.get_by_text("Strides on B: 5 of 10").is_visible()
    assert page.locator('[data-bar="strides"] > div').get_attribute("style").startswith("width:50.0%")  # 5 of 10 judged strides
    # The vote needs B walked: the buttons are off and say why; try again is on.
    assert _disabled(page, "Prefer A") and _disabled(page, "Prefer B") and _disabled(page, "No preference")
    assert page.get_by_text("Vote: walk option B first (the daemon has confirmed A)").is_visible()
    assert not _disabled(page, "Try A again")
    # Try again and prefer never look alike (outlined vs filled, and their size).
    try_box = page.get_by_role("button", name="Try A again").bounding_box()
    prefer_box = page.get_by_role("button", name="Prefer A").bounding_box()
    assert prefer_box["height"] > try_box["height"] + 10
    try_bg = page.get_by_role("button", name="Try A again").evaluate("e => getComputedStyle(e).backgroundColor")
    assert try_bg == "rgb(255, 255, 255)"
    # Heart rate and a study protocol's countdown appear once they are published.
    assert page.locator('[data-tile="heart"]').count() == 0
    scripted.heart_bpm = 104
    scripted.protocol(
        wire.ProtocolState(
            wearer="山田 花子",
            index=1,
            total=3,
            condition="Assist Off",
            mode="transparent",
            duration_s=300,
            remaining_s=192,
            phase="running",
        ),
    )
    page.locator('[data-tile="heart"] .v').wait_for(timeout=60_000)
    assert page.locator('[data-tile="heart"] .v').inner_text() == "104"
    assert "Assist Off · 2 of 3" in page.locator('[data-tile="protocol"]').inner_text()
    first = page.locator('[data-tile="protocol"] .v').inner_text()
    assert first.startswith("3:") and first <= "3:12", first
    wait_for(lambda: page.locator('[data-tile="protocol"] .v').inner_text() != first, what="the countdown moving between messages")
    # A wearer's name in CJK renders as glyphs, not boxes.
    assert page.evaluate(GLYPHS_DIFFER_JS, ".exo-session .who b"), "CJK glyphs render as boxes: install fonts-noto-cjk"
    assert page.locator(".exo-session .who b").inner_text() == "山田 花子"
    # The 3D scene is drawn and moves: the hip frames get new rotations.
    n0 = scripted_panel.updates
    wait_for(lambda: scripted_panel.updates > n0 + 10, what="live updates")
    assert page.locator("canvas").count() >= 4  # the 3D canvas and the uPlot charts
    shot(page, "assisting")
    page.get_by_role("tab", name="Profiles").click()
    page.get_by_text("Profiles of 山田 花子 (the selected wearer): 3 speeds").wait_for(timeout=60_000)
    shot(page, "profiles")


@pytest.mark.slow
def test_fault_lists_every_reason_then_estop_then_reset_clears_it(scripted, scripted_panel, browser):
    page = open_page(browser, scripted_panel.urls[0])
    observer = open_page(browser, scripted_panel.urls[1])
    wait_banner(page, "assist")
    faults = ["motor left silent for 12 ms", "joint right at 1.63 rad, beyond 1.6 rad", "motor right over-temperature (81 degC)"]
    scripted.status(state="fault", faults=faults)
    wait_banner(page, "fault")
    text = banner_text(page, "fault")
    assert "FAULT: torque is zero" in text and all(f in text for f in faults), text
    page.get_by_role("tab", name="Exo").click()
    assert not _disabled(page, "Reset fault") and _disabled(page, "Assist on") and _disabled(page, "Wearer's table")
    assert not _disabled(page, "Profile off")  # no torque is always allowed
    assert page.get_by_text("Assist on: in fault: reset it first").is_visible()
    label = page.locator("text=exo1 · FAULT: torque is zero")
    label.first.wait_for(timeout=60_000)  # the title bar says it too, where viser said "Connected"
    shot(page, "fault")
    wait_banner(observer, "fault")  # the observers see the same
    assert all(f in banner_text(observer, "fault") for f in faults)
    assert observer.get_by_role("button", name="Reset fault").count() == 0
    shot(observer, "observer-fault")

    scripted.status(state="fault", faults=["e-stop: panel e-stop button (from panel)", faults[0]])
    wait_banner(page, "estop")
    assert "fault" not in banner_kinds(page)
    assert "e-stop: panel e-stop button (from panel)" in banner_text(page, "estop")
    shot(page, "estop")
    scripted.status(state="off", faults=[])
    wait_banner(page, "off")
    assert banner_kinds(page) == ["off"] and not _disabled(page, "Assist on")


@pytest.mark.slow
def test_offline_banner_greys_every_value_with_its_age_and_disables_what_needs_the_exo(scripted, scripted_panel, browser):
    scripted.put("session_state", base_session(phase="vote", walked=["A", "B"]))
    page = open_page(browser, scripted_panel.urls[0])
    wait_banner(page, "assist")
    scripted.stop_daemon()
    wait_banner(page, "offline")
    assert banner_kinds(page)[0] == "offline" and "assist" not in banner_kinds(page)
    assert "The daemon's presence went away" in banner_text(page, "offline")
    tile = page.locator('[data-tile="speed"]')
    wait_for(lambda: "exo-stale" in (tile.get_attribute("class") or ""), what="the speed greyed")
    wait_for(lambda: " s old" in tile.inner_text(), what="the speed's age shown")
    assert page.get_by_text("NO TELEMETRY for").count() >= 1  # the plots' titles
    page.get_by_text("exo1 · EXO OFFLINE").first.wait_for(timeout=60_000)
    # Votes go to the session service and stay possible; what needs the exo is off, with why.
    assert not _disabled(page, "Prefer A") and _disabled(page, "Try A again")
    assert page.get_by_text("Try again: the exo is offline").is_visible()
    assert not _disabled(page, "E-STOP")  # never disabled: it says it may not reach the exo
    assert page.get_by_text("an e-stop from here may not reach it").is_visible()
    shot(page, "offline")
    page.get_by_role("tab", name="Exo").click()
    assert _disabled(page, "Assist on") and _disabled(page, "Assist off") and _disabled(page, "Select this wearer")
    assert page.get_by_text("as last heard").is_visible()
    scripted.start_daemon(wearer="山田 花子")
    wait_banner(page, "assist")
    assert "offline" not in banner_kinds(page)
    wait_for(lambda: "exo-stale" not in (tile.get_attribute("class") or ""), what="the speed live again")


@pytest.mark.slow
def test_session_service_gone_and_laptop_lost(scripted, scripted_panel, browser):
    scripted.put("session_state", base_session())
    page = open_page(browser, scripted_panel.urls[0])
    page.get_by_text("Walking with B").wait_for(timeout=60_000)
    scripted.presence("laptop_alive", False)
    wait_banner(page, "service_gone")
    assert "No session service for" in banner_text(page, "service_gone")
    assert page.locator(".exo-session.exo-stale").count() == 1
    assert page.get_by_text("as last heard").first.is_visible()
    for name in ("Try A again", "Try B again", "Prefer A", "Prefer B", "No preference"):
        assert _disabled(page, name), name
    assert page.get_by_text("Vote: the session service is gone").is_visible()
    shot(page, "service-gone")
    # The daemon notices too and falls back on its own.
    scripted.status(laptop_present=False, events=["t=99.00s laptop lost during a trial: fell back to table"])
    wait_banner(page, "laptop_lost")
    assert "fell back to table" in banner_text(page, "laptop_lost")
    shot(page, "laptop-lost")
    scripted.presence("laptop_alive", True)
    scripted.status(laptop_present=True, events=[])
    wait_for(lambda: not {"laptop_lost", "service_gone"} & set(banner_kinds(page)), what="both banners gone")


@pytest.mark.slow
def test_break_countdown_pause_and_another_sessions_lease(scripted, scripted_panel, browser):
    page = open_page(browser, scripted_panel.urls[0])
    scripted.put("session_state", base_session(phase="break", break_remaining_s=300.0, walking_s=900.0))
    wait_banner(page, "break")
    t0 = banner_text(page, "break")
    left = re.search(r"BREAK: (\d+):(\d\d) left", t0)
    assert left and 240 <= 60 * int(left[1]) + int(left[2]) <= 300, t0
    wait_for(lambda: banner_text(page, "break") != t0, what="the break counting down on its own")
    assert not _disabled(page, "Resume") and _disabled(page, "Pause: no torque") and _disabled(page, "Prefer A")
    shot(page, "break")
    scripted.put("session_state", base_session(phase="paused", message="walking at 0.62 m/s, not 1.00: paused"))
    wait_banner(page, "paused")
    assert "walking at 0.62 m/s, not 1.00: paused" in banner_text(page, "paused")
    shot(page, "paused")
    scripted.put("session_state", base_session(phase="done", va=0.8, message="optimized profile written to the table at 1 m/s"))
    page.get_by_text("Session done · validation accuracy 0.80").wait_for(timeout=60_000)
    scripted.status(lease_holder="laptop-3 (pid 4121)", lease_session=12, lease_wearer="Ana Müller")
    wait_banner(page, "lease")
    assert "laptop-3 (pid 4121), for Ana Müller" in banner_text(page, "lease")
    page.get_by_role("tab", name="Exo").click()
    assert _disabled(page, "Wearer's table") and _disabled(page, "Select this wearer")
    page.get_by_text("Profile: session 12 (laptop-3 (pid 4121)) holds the exo").wait_for(timeout=60_000)
    shot(page, "lease")


UPLOTS_JS = """
() => Object.values(window.__viserTestpoints?.uplots ?? {}).map(u => [
  u.chart.root.querySelector(".u-title")?.textContent ?? "", u.chart.series.length])
"""


@pytest.mark.slow
def test_a_new_session_starts_from_empty_plots(scripted, scripted_panel, browser):
    page = open_page(browser, scripted_panel.urls[0])
    scripted.put("session_state", base_session())

    def series(title: str) -> int:
        return next((n for t, n in page.evaluate(UPLOTS_JS) if t.startswith(title)), -1)

    wait_for(lambda: series("Every proposal") == 9, what="8 proposals drawn")
    scripted.put(
        "session_state", base_session(session_id=8, iteration=0, votes_stored=0, past=[], phase="starting", option_a=None, option_b=None)
    )
    wait_for(lambda: series("Every proposal") == 2, what="the new session's empty proposals plot")
    page.get_by_text("Session 8").first.wait_for(timeout=60_000)


ICON_STROKE_JS = "() => getComputedStyle(document.querySelector('svg.tabler-icon-cloud-check')).stroke"


@pytest.mark.slow
def test_banners_end_with_the_session_and_the_daemon_process_and_a_reset_shows_what_the_daemon_said(scripted, scripted_panel, browser):
    scripted.status(pid=101, started=1000.0, t=100.0)
    scripted.put("session_state", base_session())
    page = open_page(browser, scripted_panel.urls[0])
    page.get_by_text("Walking with B").wait_for(timeout=60_000)
    # The session service stops the session (SIGTERM): it says so, then its token goes, and the
    # daemon, seeing the laptop go, falls back; none of it is left as an alarm.
    stopped = "stopped: 3 votes stored; the same `exo session run` command resumes it"
    scripted.put("session_state", base_session(phase="stopped", message=stopped))
    page.get_by_text("Session stopped", exact=True).wait_for(timeout=60_000)
    scripted.presence("laptop_alive", False)
    scripted.status(laptop_present=False, t=100.5, events=["t=100.40s laptop lost during a trial: fell back to table"])
    view = scripted_panel.views[0]
    wait_for(lambda: "not seen by the exo" in str(view._sent.get("exo")), what="the loss pushed to the browser")  # the Exo tab's words
    page.evaluate(DRAWN_JS)
    assert banner_kinds(page) == ["assist"], banner_kinds(page)
    assert page.get_by_text("stopped: 3 votes stored").is_visible()
    assert _disabled(page, "Prefer A") and page.get_by_text("Vote: session 7 was stopped").is_visible()
    assert "Ends on Assist off" in banner_text(page, "assist")  # each banner names its end
    # The e-stop, then a reset the daemon takes while its fault stays: the panel says so, in red.
    page.get_by_role("button", name="E-STOP").click()
    page.get_by_text("E-stop sent").first.wait_for(timeout=60_000)
    scripted.status(state="fault", faults=["e-stop: panel e-stop button (from panel)", "motor left silent for 12 ms"])
    wait_banner(page, "estop")
    assert "Clears when the daemon leaves fault" in banner_text(page, "estop")
    page.get_by_role("tab", name="Exo").click()
    page.get_by_role("button", name="Reset fault", exact=True).click()
    bad = page.locator('.exo-result[data-ok="false"]', has_text="Reset: still in FAULT")
    bad.wait_for(timeout=60_000)
    assert "still in fault: e-stop: panel e-stop button (from panel); motor left silent for 12 ms" in bad.inner_text()
    scripted.refuse["state"] = "the exo's own stop button is pressed: release it first"
    page.get_by_role("button", name="Reset fault", exact=True).click()
    page.locator(".exo-result", has_text="Reset refused: the exo's own stop button is pressed").wait_for(timeout=60_000)
    # Offline: the title bar's icon is not the green "connected" any more.
    scripted.stop_daemon()
    wait_banner(page, "offline")
    wait_for(lambda: page.evaluate(ICON_STROKE_JS) == "rgb(201, 42, 42)", what="the connection icon red while the exo is offline")
    shot(page, "offline-icon")
    # A new daemon process (another start time), in fault from its start: the old process's
    # "E-stop sent" goes, its fault is the new one's.
    scripted.start_daemon(wearer="山田 花子", pid=202, started=2000.0, state="fault", faults=["motor right silent"])
    wait_banner(page, "fault")
    wait_for(lambda: page.get_by_text("E-stop sent").count() == 0, what="the old process's e-stop note gone")
    assert page.evaluate(ICON_STROKE_JS) != "rgb(201, 42, 42)"

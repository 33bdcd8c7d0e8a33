"""Every action of the day, clicked in Chromium: the command that reaches its authority, and the answer shown.

The scripted daemon and service record each command and accept it or refuse it with a reason;
the panel must show that reason (the daemon's and the service's own words) where the click was.
"""

import pytest

from exo_protocol import wire
from tests.helpers import needs, wait_for
from tests.panel.conftest import open_page, shot, wait_banner
from tests.panel.scripted import base_session

pytestmark = needs("chromium")


def _click(page, name: str) -> None:
    button = page.get_by_role("button", name=name, exact=True)
    wait_for(button.is_enabled, what=f"'{name}' enabled")
    button.click()


def _pick(page, handle, option: str) -> None:
    """Choose ``option`` in a viser dropdown (a Mantine select)."""
    page.locator(f'[id="{handle._impl.uuid}"]').click()
    page.get_by_role("option", name=option, exact=True).click()


def _result(page, text: str) -> None:
    page.locator(".exo-result", has_text=text).first.wait_for(timeout=60_000)


@pytest.mark.slow
def test_assistance_profile_mode_and_wearer_reach_the_daemon_and_its_refusal_is_shown(scripted, scripted_panel, browser):
    page = open_page(browser, scripted_panel.urls[0])
    page.get_by_role("tab", name="Exo").click()
    _click(page, "Assist off")
    assert scripted.wait_for("state").op == "off"
    _result(page, "Assistance off: no motor torque")
    scripted.status(state="off")
    _click(page, "Assist on")
    assert scripted.wait_for("state", 2).op == "assist"
    scripted.status(state="assist")
    _click(page, "Transparent (zero interaction torque)")
    msg = scripted.wait_for("apply")
    assert msg.mode == "transparent" and msg.lease == ""
    _result(page, "Profile now: transparent")
    # The daemon refuses (another holder's session, in its words): the reason is shown, in red.
    why = "refused: session 12 (laptop-3 (pid 4121), wearer Ana Müller) holds the exo"
    scripted.refuse["apply"] = wire.Refused(wire.Code.LEASE_HELD, why, holder="laptop-3 (pid 4121)")
    _click(page, "Wearer's table")
    scripted.wait_for("apply", 2)
    bad = page.locator('.exo-result[data-ok="false"]', has_text=why)
    bad.wait_for(timeout=60_000)
    page.locator(".mantine-Notification-root", has_text=why).first.wait_for(timeout=60_000)  # the clicking browser's notice
    shot(page, "action-refused")
    # A wearer in another script, picked from the daemon's list.
    _pick(page, scripted_panel.views[0].wearer_pick, "Ольга")
    _click(page, "Select this wearer")
    assert scripted.wait_for("wearer").wearer == "Ольга"
    _result(page, "Selected: Ольга")
    assert any(isinstance(m, wire.TableGet) for m in scripted.received["table"])  # its table fetched at once
    scripted.refuse["wearer"] = "no wearer 'Ana Müller' on this exo"
    _pick(page, scripted_panel.views[0].wearer_pick, "Ana Müller")
    _click(page, "Select this wearer")
    _result(page, "no wearer 'Ana Müller' on this exo")
    # In a fault: reset.
    scripted.status(state="fault", faults=["motor left silent for 12 ms"])
    wait_banner(page, "fault")
    _click(page, "Reset fault")
    assert scripted.wait_for("state", 3).op == "reset"
    _result(page, "The daemon is still in fault: motor left silent for 12 ms")  # it took the reset, its status says fault


@pytest.mark.slow
def test_profile_rows_edit_and_delete_through_the_daemon(scripted, scripted_panel, browser):
    page = open_page(browser, scripted_panel.urls[0])
    page.get_by_role("tab", name="Profiles").click()
    page.get_by_text("Profiles of 山田 花子 (the selected wearer): 3 speeds").wait_for(timeout=60_000)
    view = scripted_panel.views[0]
    legend = page.locator(".exo-legend", has_text="1.40 m/s")
    assert "0.60 m/s" in legend.inner_text() and "1.00 m/s" in legend.inner_text()
    # Edit the 1.00 m/s row: the form shows its numbers, one is changed, the daemon stores it.
    _pick(page, view.row_pick, "1.00 m/s")
    b1 = page.locator(f'[id="{view.row_params[1]._impl.uuid}"]')
    wait_for(lambda: b1.input_value() == "6", what="the row's b1 in the form")
    b1.fill("7.5")
    wait_for(lambda: view.row_params[1].value == 7.5, what="the typed value at the panel")
    _click(page, "Save row")
    msg = scripted.wait_for("table", 1)
    assert isinstance(msg, wire.TableSet) and msg.wearer == "山田 花子"
    assert msg.speed_mps == 1.0 and msg.params == wire.Profile(15.0, 7.5, 35.0, 1.0, 65.0, -9.0)
    _result(page, "Saved the 1.00 m/s row of 山田 花子")
    page.locator(".exo-table td", has_text="7.5").wait_for(timeout=60_000)
    # A row the daemon's rules refuse (here its reason is scripted): shown, the table unchanged.
    scripted.refuse["table"] = "table_set: speed 5.00 m/s outside 0.10-2.50 m/s"
    _pick(page, view.row_pick, "new row")
    page.locator(f'[id="{view.row_speed._impl.uuid}"]').fill("5")
    wait_for(lambda: view.row_speed.value == 5.0, what="the typed speed at the panel")
    _click(page, "Save row")
    _result(page, "table_set: speed 5.00 m/s outside 0.10-2.50 m/s")
    shot(page, "profile-refused")
    del scripted.refuse["table"]
    # Delete the 1.40 m/s row.
    assert page.get_by_role("button", name="Delete row", exact=True).is_disabled()  # a new row: nothing to delete
    _pick(page, view.row_pick, "1.40 m/s")
    _click(page, "Delete row")

    def deletion():
        return next((m for m in scripted.received["table"] if isinstance(m, wire.TableSet) and m.delete_speed_mps is not None), None)

    wait_for(lambda: deletion() is not None, what="the row's deletion at the daemon")  # the click returns before the panel asks
    msg = deletion()
    assert msg.delete_speed_mps == 1.4 and msg.wearer == "山田 花子"
    _result(page, "Deleted the 1.40 m/s row")
    page.get_by_text("Profiles of 山田 花子 (the selected wearer): 2 speeds").wait_for(timeout=60_000)


@pytest.mark.slow
def test_session_try_vote_pause_resume_reach_the_service_and_refusals_are_shown(scripted, scripted_panel, browser):
    scripted.put("session_state", base_session(phase="trial_B", walked=["A"]))
    page = open_page(browser, scripted_panel.urls[0])
    page.get_by_text("Walking with B").wait_for(timeout=60_000)
    _click(page, "Try A again")
    msg = scripted.wait_for("session_control")
    assert (msg.op, msg.option) == ("try", "A")
    _result(page, "Option A is walked again next")
    scripted.put("session_state", base_session(phase="vote", walked=["A", "B"]))
    _click(page, "Prefer B")
    vote = scripted.wait_for("vote")
    assert (vote.choice, vote.session_id, vote.iteration) == ("B", 7, 3) and vote.vote_id
    _result(page, "Vote stored (prefer B)")
    shot(page, "vote-stored")
    # The service refuses (its words): shown.
    scripted.refuse["vote"] = "vote refused: walk option B first (the daemon has not confirmed it walked)"
    _click(page, "No preference")
    assert scripted.wait_for("vote", 2).choice == "none"
    _result(page, "vote refused: walk option B first (the daemon has not confirmed it walked)")
    assert page.get_by_role("button", name="Pause: no torque", exact=True).is_disabled()  # at the vote the service does not pause
    page.get_by_text("Pause: at the vote: vote or try an option again").wait_for(timeout=60_000)
    scripted.put("session_state", base_session(phase="trial_A", walked=[]))
    _click(page, "Pause: no torque")
    msg = scripted.wait_for("session_control", 2)
    assert (msg.op, msg.option) == ("pause", "off")
    _result(page, "Paused: no torque")
    scripted.put("session_state", base_session(phase="paused", walked=["A", "B"]))
    _click(page, "Resume")
    assert scripted.wait_for("session_control", 3).op == "resume"
    _result(page, "Resumed at the same pair")
    scripted.refuse["session_control"] = "cannot resume: the daemon measures 0.62 m/s, the session is at 1.00 m/s"
    _click(page, "Resume")
    _result(page, "cannot resume: the daemon measures 0.62 m/s")
    scripted.put("session_state", base_session(phase="trial_A", walked=[]))
    _click(page, "Pause: assist with the table")
    msg = scripted.wait_for("session_control", 5)
    assert (msg.op, msg.option) == ("pause", "table")

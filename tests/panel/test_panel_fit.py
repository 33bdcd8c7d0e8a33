"""The panel fits the laptop it runs on: at the vote, with any one banner, what a clinician needs
is in view without scrolling, in Chromium at three screen sizes (one page, resized)."""

import os
from pathlib import Path

import pytest

from tests.helpers import needs
from tests.panel.conftest import DRAWN_JS, open_page, wait_banner
from tests.panel.scripted import base_session

pytestmark = needs("chromium")

SIZES = ((1920, 1080), (1366, 768), (1280, 720))  # a clinic's monitor, a common laptop, 1920 x 1080 at 150 %
LOST = "t=99.00s laptop lost during a trial: fell back to table"
FAULTS = ["motor left silent for 12 ms", "joint right at 1.63 rad, beyond 1.6 rad", "motor right over-temperature (81 degC)"]

# Each element's box (viewport px), the scroll of the panels, the cadence unit inside its tile,
# the 3D torque labels inside the 3D view.
MEASURE_JS = """
() => {
  const box = el => { if (!el) return null; const b = el.getBoundingClientRect(); return [b.left, b.top, b.right, b.bottom]; };
  const button = t => Array.from(document.querySelectorAll("button")).find(b => b.textContent.trim() === t);
  const out = { buttons: {}, titles: [], labels: [] };
  for (const t of ["E-STOP", "Prefer A", "Prefer B", "No preference", "Pause: assist with the table", "Pause: no torque", "Resume"])
    out.buttons[t] = box(button(t));
  out.titles = Array.from(document.querySelectorAll(".exo-banner .t")).map(e => [e.textContent, box(e)]);
  const tile = document.querySelector('[data-tile="cadence"]');
  out.tile = box(tile); out.unit = box(tile.querySelector(".u")); out.tile_overflows = tile.scrollWidth > tile.clientWidth;
  out.canvas = box(Array.from(document.querySelectorAll("canvas")).sort((a, b) =>
    b.getBoundingClientRect().height - a.getBoundingClientRect().height)[0]);
  const leaves = Array.from(document.querySelectorAll("div, span")).filter(e => e.children.length === 0);
  out.labels = leaves.filter(e => /^(left|right) hip [+-]/.test(e.textContent)).map(e => [e.textContent, box(e)]);
  out.scrolled = Array.from(document.querySelectorAll("div")).some(e => e.scrollTop > 0);
  return out;
}
"""


def _inside(inner, outer) -> bool:
    """Whether box ``inner`` (left, top, right, bottom) lies within ``outer`` (half a pixel of rounding)."""
    if inner is None:
        return False
    return all(inner[i] >= outer[i] - 0.5 for i in (0, 1)) and all(inner[i] <= outer[i] + 0.5 for i in (2, 3))


def _artifacts(tmp_path: Path) -> Path:
    """Where the screenshots go: ``$EXO_PANEL_SHOTS`` if set, else this test's tmp dir."""
    out = Path(os.environ.get("EXO_PANEL_SHOTS") or tmp_path / "panel-fit")
    out.mkdir(parents=True, exist_ok=True)
    return out


def _banners(scripted):
    """Each banner a session at the vote can show beside the state, set up and then undone."""
    st = scripted.status_msg

    def status(**kw):
        return lambda: scripted.status(**kw), lambda: scripted.status(st)

    def presence(name):
        return lambda: scripted.presence(name, False), lambda: scripted.presence(name, True)

    def offline():
        scripted.stop_daemon()

    def online():
        scripted.start_daemon(wearer=st.wearer)

    return {
        "assist": (lambda: None, lambda: None),
        "estop": status(state="fault", faults=["e-stop: panel e-stop button (from panel)", FAULTS[0]]),
        "fault": status(state="fault", faults=FAULTS),
        "offline": (offline, online),
        "service_gone": presence("laptop_alive"),
        "laptop_lost": status(laptop_present=False, events=[LOST]),
        "warning": status(warnings=["exo.yaml did not load: defaults in use", "profiles.yaml: row 1.4 m/s skipped"]),
        "lease": status(lease_holder="laptop-3 (pid 4121)", lease_session=12, lease_wearer="Ana Müller"),
    }


@pytest.mark.slow
def test_at_the_vote_the_estop_the_state_and_the_vote_are_in_view_at_each_screen_size(scripted, scripted_panel, browser, tmp_path):
    scripted.heart_bpm = 104  # a fourth tile: the narrowest tiles a session shows
    scripted.put("session_state", base_session(phase="vote", walked=["A", "B"]))
    page = open_page(browser, scripted_panel.urls[0])
    page.get_by_text("Which felt better?", exact=True).wait_for(timeout=10_000)
    page.locator('[data-tile="heart"]').wait_for(timeout=10_000)
    shots = _artifacts(tmp_path)
    problems = []
    for kind, (make, undo) in _banners(scripted).items():
        make()
        wait_banner(page, kind)
        for w, h in SIZES:
            page.set_viewport_size({"width": w, "height": h})
            page.evaluate(DRAWN_JS)
            page.evaluate(DRAWN_JS)
            m = page.evaluate(MEASURE_JS)
            view = (0, 0, w, h)
            need = ["E-STOP", "Prefer A", "Prefer B", "No preference"]
            if w >= 1920:
                need += ["Pause: assist with the table", "Pause: no torque", "Resume"]
            for name in need:
                if not _inside(m["buttons"][name], view):
                    problems.append(f"{kind} at {w}x{h}: {name} at {m['buttons'][name]}")
            for title, b in m["titles"]:
                if not _inside(b, view):
                    problems.append(f"{kind} at {w}x{h}: banner {title!r} at {b}")
            if m["scrolled"]:
                problems.append(f"{kind} at {w}x{h}: a panel is scrolled")
            if not _inside(m["unit"], m["tile"]) or m["tile_overflows"]:
                problems.append(f"{kind} at {w}x{h}: 'steps/min' {m['unit']} clipped in its tile {m['tile']}")
            if kind == "assist":
                canvas = m["canvas"]
                assert canvas[2] - canvas[0] >= 200, f"the 3D view at {w}x{h} is {canvas[2] - canvas[0]:.0f} px wide"
                assert len(m["labels"]) == 2, m["labels"]
                for text, b in m["labels"]:
                    if not _inside(b, canvas):
                        problems.append(f"at {w}x{h}: the 3D label {text!r} at {b} is cut by the 3D view {canvas}")
            if kind in ("assist", "service_gone"):
                page.screenshot(path=str(shots / f"panel-{w}x{h}-{kind}.png"))
        undo()
    print(f"panel screenshots at each size: {shots}")
    assert not problems, "\n".join(problems)
    assert len(list(shots.glob("panel-*x*-*.png"))) == 2 * len(SIZES)

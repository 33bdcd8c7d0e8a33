"""The panel fits the laptop it runs on: at the vote, with any one banner, what a clinician needs
is in view without scrolling, in Chromium at three screen sizes (one page, resized)."""

import math
import os
from pathlib import Path

import pytest

from exo_panel.scene import HIP_Y, HIP_Z
from tests.helpers import needs
from tests.panel.conftest import DRAWN_JS, SETTLED_JS, open_page, wait_banner
from tests.panel.scripted import base_session

pytestmark = needs("chromium")

SIZES = ((1920, 1080), (1366, 768), (1280, 720))  # a clinic's monitor, a common laptop, 1920 x 1080 at 150 %
LOST = "t=99.00s laptop lost during a trial: fell back to table"
FAULTS = ["motor left silent for 12 ms", "joint right at 1.63 rad, beyond 1.6 rad", "motor right over-temperature (81 degC)"]

# The figure's extremes (m, as exo_panel.scene draws it, the legs swung 0.35 rad) and the
# points the two torque labels hang from ("left hip +9.0 Nm": about 150 px wide).
SWING = 0.85 * math.sin(0.35)
FIGURE = [
    ("the head", (0.0, 0.0, HIP_Z + 0.84)),
    ("the backpack", (-0.22, 0.13, HIP_Z + 0.32)),
    ("the left motor", (0.0, HIP_Y + 0.11, HIP_Z)),
    ("the right motor", (0.0, -HIP_Y - 0.11, HIP_Z)),
    ("a foot ahead", (SWING, HIP_Y, 0.1)),
    ("a foot behind", (-SWING, -HIP_Y, 0.1)),
    ("the left torque label", (0.0, 0.0, -0.04)),
    ("the right torque label", (0.0, 0.0, -0.17)),
]
LABEL_HALF_PX = 80.0

# Each element's box (viewport px), the scroll of the panels, the cadence unit inside its tile,
# the 3D torque labels inside the 3D view.
MEASURE_JS = """
(POINTS) => {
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
  // Where the scene's points fall in the 3D view (viewport px), through the browser's own camera.
  // The scene's points are in viser's world (z up), which the head's parent frame places in three.js's.
  const M = window.__viserMutable, cam = M.camera, head = M.nodeRefFromName["/body/head"];
  cam.updateMatrixWorld();
  head.updateWorldMatrix(true, false);
  const mul = (m, v) => [0, 1, 2, 3].map(r => m[r] * v[0] + m[4 + r] * v[1] + m[8 + r] * v[2] + m[12 + r] * v[3]);
  out.points = POINTS.map(([name, p]) => {
    const world = mul(head.parent.matrixWorld.elements, [...p, 1]);
    const c = mul(cam.projectionMatrix.elements, mul(cam.matrixWorldInverse.elements, world));
    const [x, y] = [c[0] / c[3], c[1] / c[3]];
    const [l, t, r, b] = out.canvas;
    return [name, l + (x + 1) / 2 * (r - l), t + (1 - y) / 2 * (b - t)];
  });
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
    page.get_by_text("Which felt better?", exact=True).wait_for(timeout=60_000)
    page.locator('[data-tile="heart"]').wait_for(timeout=60_000)
    shots = _artifacts(tmp_path)
    problems = []
    for w, h in SIZES:  # the outer loop: a resize redraws the 3D view, a banner only the panel
        page.set_viewport_size({"width": w, "height": h})
        assert page.evaluate(SETTLED_JS), f"the panel at {w}x{h} still moves 10 s after the resize"
        for kind, (make, undo) in _banners(scripted).items():
            make()
            wait_banner(page, kind)
            page.evaluate(DRAWN_JS)
            page.evaluate(DRAWN_JS)
            m = page.evaluate(MEASURE_JS, FIGURE)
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
                for name, x, y in m["points"]:
                    half = LABEL_HALF_PX if "label" in name else 0.0  # a label is centred on its point
                    if not (canvas[0] + half <= x <= canvas[2] - half and canvas[1] <= y <= canvas[3] - (30 if "label" in name else 0)):
                        problems.append(f"at {w}x{h}: {name} at ({x:.0f}, {y:.0f}) is cut by the 3D view {canvas}")
            if kind in ("assist", "service_gone"):
                page.screenshot(path=str(shots / f"panel-{w}x{h}-{kind}.png"))
            undo()
    print(f"panel screenshots at each size: {shots}")
    assert not problems, "\n".join(problems)
    assert len(list(shots.glob("panel-*x*-*.png"))) == 2 * len(SIZES)

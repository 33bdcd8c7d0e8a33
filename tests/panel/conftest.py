"""Browser fixtures for the panel: Debian's Chromium through playwright, screenshots as artifacts."""

import shutil
from pathlib import Path

import pytest
from playwright import sync_api as playwright

from exo_bench.panel_browsers import CHROMIUM_FLAGS
from exo_panel.panel import Panel, PanelSettings
from exo_protocol import wire
from tests.helpers import free_port, wait_for
from tests.panel.scripted import ScriptedExo

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parents[2] / "runs" / "test-artifacts"
VIEWPORT = {"width": 1920, "height": 1080}  # a clinic's monitor or laptop
TABLE = wire.Table(
    rows=[
        wire.TableRow(0.6, [12.0, 4.0, 33.0, 1.0, 62.0, -7.0]),
        wire.TableRow(1.0, [15.0, 6.0, 35.0, 1.0, 65.0, -9.0]),
        wire.TableRow(1.4, [18.0, 8.0, 38.0, 2.0, 70.0, -11.0]),
    ],
    wearer="山田 花子",
    wearers=["山田 花子", "Ana Müller", "Ольга"],
)


@pytest.fixture(scope="package")  # closed with the panel tests: its event loop must not outlive them
def chromium():
    """One Chromium for every test of the run (each test's pages are its own, closed after it)."""
    with playwright.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        yield b
        b.close()


@pytest.fixture
def browser(chromium):
    """The run's Chromium; the pages a test opens are closed when it ends (a page left open
    would go on drawing, and reconnecting to a panel that is gone)."""
    yield chromium
    for context in chromium.contexts:
        context.close()


@pytest.fixture
def scripted(endpoint):
    """A scripted daemon + session service (the panel connects to it), walking, with a table."""
    with ScriptedExo(endpoint) as exo:
        exo.table_msg = TABLE
        exo.start_daemon(wearer=TABLE.wearer)
        exo.presence("laptop_alive", True)
        yield exo


@pytest.fixture
def scripted_panel(scripted, endpoint):
    # The 3D pose once a second: the scene is still drawn from telemetry, and the browser (with
    # no GPU here) keeps a core for the pages the test drives; a session on the real daemon and
    # the panel bench's browsers see it posed at every update.
    s = PanelSettings(connect=(endpoint,), port=free_port(), observer_port=free_port(), update_hz=10, scene_hz=1.0)
    with Panel(s) as p:
        wait_for(lambda: p.data.status is not None, what="the scripted daemon's status in the panel")
        scripted.table(TABLE)  # published again now that the panel listens
        wait_for(lambda: p.data.table is not None, what="the table in the panel")
        yield p


# Headless Chromium renders WebGL in software and viser says so in a notice over the 3D scene;
# a clinic's browser has a GPU. Closed by script whenever it appears (playwright's click waits
# for its animation to settle, seconds on a loaded machine).
CLOSE_NOTICE_JS = """
setInterval(() => document.querySelectorAll(".mantine-Notification-root").forEach(n => {
  if (n.textContent.includes("Software WebGL")) n.querySelector("button")?.click();
}), 100);
"""
# Resolves once the browser has drawn two frames since the call: what the page holds now
# (the latest push, the 3D scene's pose) is on the screen.
DRAWN_JS = "() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))"
# Resolves once every button has stood still for 10 frames in a row (at most 10 s): viser
# slides its panels into place after a window resize (about 0.3 s), and a box measured
# during the slide is where the panel was, not where it stays.
SETTLED_JS = """
() => new Promise(resolve => {
  const boxes = () => JSON.stringify(Array.from(document.querySelectorAll("button")).map(b => {
    const r = b.getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom];
  }));
  let last = boxes(), still = 0;
  const started = performance.now();
  const step = () => {
    const now = boxes();
    still = now === last ? still + 1 : 0;
    last = now;
    if (still >= 10 || performance.now() - started > 10000) resolve(still >= 10);
    else requestAnimationFrame(step);
  };
  requestAnimationFrame(step);
})
"""


def open_page(browser, url: str):
    """A page on ``url`` once the panel has drawn."""
    page = browser.new_page(viewport=VIEWPORT)
    page.add_init_script(CLOSE_NOTICE_JS)
    page.goto(url)
    page.locator(".exo-banner").first.wait_for(timeout=60_000)  # a loaded machine: the first page takes long
    return page


def shot(page, name: str) -> Path:
    """A screenshot of what a clinician sees now, as ``runs/test-artifacts/panel-<name>.png``."""
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / f"panel-{name}.png"
    page.locator(".mantine-Notification-root", has_text="Software WebGL").wait_for(state="detached", timeout=5_000)
    page.evaluate(DRAWN_JS)
    page.screenshot(path=str(path))
    return path


def banner_kinds(page) -> list[str]:
    return page.locator(".exo-banner").evaluate_all("els => els.map(e => e.dataset.kind)")


HAS_BANNER_JS = "kind => Array.from(document.querySelectorAll('.exo-banner')).some(e => e.dataset.kind === kind)"


def wait_banner(page, kind: str, timeout: float = 30.0) -> None:
    """Until the panel shows a ``kind`` banner (checked in the page every 100 ms: a loaded
    machine's page may draw no frame for seconds, and a check at each frame would wait on it)."""
    try:
        page.wait_for_function(HAS_BANNER_JS, arg=kind, timeout=timeout * 1000, polling=100)
    except playwright.TimeoutError:
        raise AssertionError(f"no {kind} banner: the panel shows {banner_kinds(page)}") from None


def banner_text(page, kind: str) -> str:
    return page.locator(f'.exo-banner[data-kind="{kind}"]').inner_text()

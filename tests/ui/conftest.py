"""Browser fixtures for the panel: Debian's Chromium through playwright, screenshots as artifacts."""

import shutil
import time
from pathlib import Path

import pytest
from playwright import sync_api as playwright

from bench.panel_browsers import CHROMIUM_FLAGS
from shared import wire
from tests.helpers import free_port, wait_for
from tests.ui.scripted import ScriptedExo
from ui.panel import Panel, PanelSettings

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


@pytest.fixture
def browser():
    with playwright.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        yield b
        b.close()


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
    s = PanelSettings(connect=(endpoint,), port=free_port(), observer_port=free_port(), update_hz=10)
    with Panel(s) as p:
        wait_for(lambda: p.data.status is not None, what="the scripted daemon's status in the panel")
        scripted.table(TABLE)  # published again now that the panel listens
        wait_for(lambda: p.data.table is not None, what="the table in the panel")
        yield p


CLOSE_NOTICE_JS = """
() => document.querySelectorAll(".mantine-Notification-root").forEach(n => {
  if (n.textContent.includes("Software WebGL")) n.querySelector("button")?.click();
})
"""


def open_page(browser, url: str):
    """A page on ``url`` once the panel has drawn, without Chromium's software-rendering notice."""
    page = browser.new_page(viewport=VIEWPORT)
    page.goto(url)
    page.locator(".exo-banner").first.wait_for(timeout=20_000)
    # Headless Chromium renders WebGL in software and viser says so in a notice over the 3D
    # scene; a clinic's browser has a GPU. Closed by script: playwright's click waits for its
    # animation to settle, seconds on a loaded machine.
    try:
        page.locator(".mantine-Notification-root", has_text="Software WebGL").wait_for(timeout=3_000)
    except playwright.TimeoutError:
        return page
    page.evaluate(CLOSE_NOTICE_JS)
    return page


def shot(page, name: str) -> Path:
    """A screenshot of what a clinician sees now, as ``runs/test-artifacts/panel-<name>.png``."""
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / f"panel-{name}.png"
    page.evaluate(CLOSE_NOTICE_JS)  # viser may show it late on a loaded machine
    page.wait_for_timeout(700)  # the browser draws the latest push (and the 3D scene its frame)
    page.screenshot(path=str(path))
    return path


def banner_kinds(page) -> list[str]:
    return page.locator(".exo-banner").evaluate_all("els => els.map(e => e.dataset.kind)")


def wait_banner(page, kind: str, timeout: float = 15.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if kind in banner_kinds(page):
            return
        page.wait_for_timeout(100)
    raise AssertionError(f"no {kind} banner: the panel shows {banner_kinds(page)}")


def banner_text(page, kind: str) -> str:
    return page.locator(f'.exo-banner[data-kind="{kind}"]').inner_text()

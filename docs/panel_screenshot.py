"""docs/panel.png: the panel during a preference session on the simulated exo, as a clinician sees it.

The real daemon (simulated exo, walking at 1 m/s in real time), the real session service
with a simulated wearer who votes, and the panel, all on loopback; Debian's Chromium draws
the panel at 1920x1080 once a few comparisons are done and option B is being walked.

    .venv/bin/python docs/panel_screenshot.py [--out docs/panel.png]
"""

from __future__ import annotations

import argparse
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from exo_bench.panel_browsers import CHROMIUM_FLAGS  # noqa: E402
from exo_daemon.assembly import build_daemon  # noqa: E402
from exo_daemon.control.table_file import load_profile_table  # noqa: E402
from exo_daemon.network.node import DaemonNode  # noqa: E402
from exo_daemon.settings import ExoConfig, load_exo_config  # noqa: E402
from exo_daemon.simulation.backend import SimulatedMotors  # noqa: E402
from exo_daemon.simulation.walker import Treadmill  # noqa: E402
from exo_panel.panel import Panel, PanelSettings  # noqa: E402
from exo_pbbo.session.runner import SessionRunner  # noqa: E402
from exo_pbbo.session.service import ServiceSettings, SessionService, SessionStopped  # noqa: E402
from exo_pbbo.session.store import SessionStore  # noqa: E402
from exo_pbbo.settings import load_pbbo_config  # noqa: E402
from exo_pbbo.wearers import SimulatedWearer  # noqa: E402
from exo_protocol.config_loader import build, to_dict  # noqa: E402

WEARER = "山田 花子"
IDEAL = [18.0, 7.0, 38.0, 1.5, 70.0, -10.0]  # the simulated wearer's hidden best profile
VOTES_BEFORE = 3  # comparisons voted before the screenshot


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(cond, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise SystemExit(f"timed out waiting for {what}")
        time.sleep(0.1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "panel.png"))
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    args = ap.parse_args()
    endpoint = f"tcp/127.0.0.1:{_port()}"
    tmp = Path(tempfile.mkdtemp(prefix="panel-shot-"))
    d = to_dict(load_exo_config())
    d["network"] |= {"listen": [endpoint]}
    cfg = build(ExoConfig, d)
    dm = build_daemon(cfg, load_profile_table(), SimulatedMotors(cfg, Treadmill(1.0), pace=1.0))
    node = DaemonNode(cfg, dm.loop, dm.profile, tmp / "profiles.yaml")
    node.start()
    dm.loop.supervisor.request_assist()
    loop = threading.Thread(target=dm.loop.run, args=(None,), daemon=True)
    loop.start()
    panel = Panel(PanelSettings(connect=(endpoint,), port=_port(), observer_port=None)).start()
    try:
        with SessionStore(tmp / "sessions.db") as store:
            runner = SessionRunner.create(store, WEARER, 1.0, load_pbbo_config(), seed=4)
            settings = ServiceSettings(connect=[endpoint], strides_per_trial=8)
            with SessionService(runner, settings, wearer=SimulatedWearer(IDEAL, seed=4)) as svc:

                def run() -> None:
                    try:
                        svc.run()
                    except SessionStopped:
                        pass

                th = threading.Thread(target=run, daemon=True)
                th.start()

                def walking_b_after_votes() -> bool:
                    s = panel.data.session
                    return s is not None and s.votes_stored >= VOTES_BEFORE and s.phase == "trial_B" and s.strides_walked >= 4

                _wait(walking_b_after_votes, 300, f"option B walked after {VOTES_BEFORE} votes")
                with sync_playwright() as pw:
                    browser = pw.chromium.launch(executable_path=args.chromium, args=CHROMIUM_FLAGS)
                    page = browser.new_page(viewport={"width": 1920, "height": 1080})
                    page.goto(panel.urls[0])
                    page.locator(".exo-banner").first.wait_for(timeout=30_000)
                    page.get_by_text("Walking with B").wait_for(timeout=30_000)
                    # Headless Chromium has no GPU and viser says so in a notice; a clinic's browser has one.
                    notice = page.locator(".mantine-Notification-root", has_text="Software WebGL")
                    notice.wait_for(timeout=10_000)
                    notice.locator("button").click()
                    notice.wait_for(state="detached", timeout=10_000)
                    page.wait_for_timeout(1500)  # the live plots fill their 4 s window
                    page.screenshot(path=args.out)
                    browser.close()
                svc.stop()  # the session ends at its next wait and lets the exo go
                th.join(timeout=30)
    finally:
        panel.close()
        dm.loop.request_stop()
        loop.join(timeout=10)
        node.close()
        dm.close()
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

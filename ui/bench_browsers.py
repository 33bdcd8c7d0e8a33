"""The browser side of ``exo bench panel``, in a process of its own.

Playwright's Python client runs an event loop and parses every websocket frame the
browsers receive; inside the daemon's process that work would hold the GIL the control
thread needs, which is no part of the exo (the browsers are on the laptop). So the bench
runs this module as a child: ``python -m ui.bench_browsers --ports P1 P2 --seconds S``
opens one headless Chromium page on each port, lets them settle, prints ``measuring``,
counts the websocket messages each page receives for ``S`` seconds, and prints one JSON
line ``{"rates": [msgs/s, msgs/s]}``.
"""

from __future__ import annotations

import argparse
import json
import time

# Debian's Chromium, headless, with nothing that reaches for the internet.
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage", "--enable-unsafe-swiftshader"]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ui.bench_browsers", description=__doc__)
    ap.add_argument("--ports", type=int, nargs="+", required=True, help="one page per port on 127.0.0.1")
    ap.add_argument("--seconds", type=float, required=True)
    ap.add_argument("--settle-s", type=float, default=2.0, help="seconds between loading the pages and counting")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    args = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    frames = [0] * len(args.ports)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=args.chromium, args=CHROMIUM_FLAGS)
        try:
            pages = []
            for i, port in enumerate(args.ports):
                page = browser.new_page()
                page.on("websocket", lambda ws, i=i: ws.on("framereceived", lambda _f, i=i: frames.__setitem__(i, frames[i] + 1)))
                page.goto(f"http://127.0.0.1:{port}")
                pages.append(page)
            pages[0].wait_for_timeout(1000 * args.settle_s)
            print("measuring", flush=True)
            f0, start = list(frames), time.monotonic()
            while time.monotonic() - start < args.seconds:
                pages[0].wait_for_timeout(200)  # keeps playwright's event loop delivering frame events
            elapsed = time.monotonic() - start
            print(json.dumps({"rates": [(frames[i] - f0[i]) / elapsed for i in range(len(frames))]}), flush=True)
        finally:
            browser.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

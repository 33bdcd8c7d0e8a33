"""The browser side of ``exo bench panel``, in a process of its own.

Playwright's Python client runs an event loop and parses every websocket frame the
browsers receive; inside the daemon's process that work would hold the GIL the control
thread needs, which is no part of the exo (the browsers are on the laptop). So the bench
runs this module as a child: ``python -m exo_bench.panel_browsers --ports P1 P2 --seconds S``
opens one headless Chromium page on each port (``--viewport``, 1920x1080 by default: the
panel's 3D scene gets the width a clinic's monitor gives it), lets them settle, prints ``measuring``,
counts the panel updates each page receives for ``S`` seconds, and prints one JSON line
``{"rates": [updates/s, ...], "scene_rates": [3D updates/s, ...], "browser_cpu_s": s,
"cpu_per_update_s": s, "seconds": s}``: the CPU
time (user + system) of every process under this one (Playwright's driver, Chromium's
browser, GPU and renderer processes) over the counted seconds, read from ``/proc``, in all
and per update received (both pages together).
"""

from __future__ import annotations

import argparse
import json
import os
import time

# Debian's Chromium, headless, with nothing that reaches for the internet; every page is drawn
# as a page in front (two pages stand for two screens: Chromium would otherwise throttle the
# one behind, its timers and frames, and count it slow).
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage", "--enable-unsafe-swiftshader",
                  "--disable-background-timer-throttling", "--disable-renderer-backgrounding",
                  "--disable-backgrounding-occluded-windows"]  # fmt: skip


# Counted in the page, from the batches viser's websocket worker hands to it: a panel update
# sends new data to both hips' torque plots (known by the uuids their creation messages carry
# with the titles "Left hip ..." / "Right hip ..."), so updates received = their data updates
# / 2; the 3D scene's updates are the new rotations of the left hip's frame. (Playwright's own
# websocket-frame events would copy every message through the DevTools protocol to its driver
# and on to this process, CPU the measured browsers then lack and a wearer's browser never
# spends; and a websocket message is not an update: viser packs and splits them as it flushes.)
COUNT_UPDATES_JS = """
(() => {
  const Native = window.Worker;
  window.__exoTorqueUpdates = 0;
  window.__exoSceneUpdates = 0;
  const torque = new Set();
  window.Worker = class extends Native {
    constructor(...args) {
      super(...args);
      this.addEventListener("message", (e) => {
        if (!e.data || e.data.type !== "message_batch") return;
        for (const m of e.data.messages) {
          if (m.type === "GuiUplotMessage" && m.props && /^(Left|Right) hip/.test(m.props.title || "")) {
            torque.add(m.uuid);
          } else if (m.type === "GuiUpdateMessage" && torque.has(m.uuid) && m.updates && m.updates.data) {
            window.__exoTorqueUpdates += 1;
          } else if (m.type === "SetOrientationMessage" && m.name === "/exo/left/hip") {
            window.__exoSceneUpdates += 1;
          }
        }
      });
    }
  };
})();
"""
UPDATES_JS = "window.__exoTorqueUpdates / 2"
SCENE_JS = "window.__exoSceneUpdates"


def check_viewport(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` in px as two ints, 320x240 to 7680x4320; ValueError saying what is wrong."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise ValueError(f"must be WIDTHxHEIGHT in px, got {text!r}")
    width, height = (int(p) for p in parts)
    if not (320 <= width <= 7680 and 240 <= height <= 4320):
        raise ValueError(f"must be 320x240 to 7680x4320 px, got {text!r}")
    return width, height


def _parent_and_cpu_s(pid: int | str) -> tuple[int, float] | None:
    """``(parent pid, CPU seconds user + system so far)`` of process ``pid``, every thread of it; None once gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    # after "pid (comm)": state, ppid, ...; utime and stime are the stat file's fields 14 and 15
    return int(fields[1]), (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def process_cpu_s(pid: int) -> float:
    """CPU seconds (user + system) so far of process ``pid`` (every thread of it); 0.0 once gone."""
    got = _parent_and_cpu_s(pid)
    return 0.0 if got is None else got[1]


def descendants(root: int) -> dict[int, float]:
    """The processes descended from ``root`` (not root), each with its CPU seconds (user + system) so far."""
    parent: dict[int, int] = {}
    cpu: dict[int, float] = {}
    for name in os.listdir("/proc"):
        got = _parent_and_cpu_s(name) if name.isdigit() else None
        if got is not None:  # None: not a process, or gone meanwhile
            parent[int(name)], cpu[int(name)] = got
    found = {}
    for pid, t in cpu.items():
        p, hops = parent.get(pid), 0
        while p is not None and p > 1 and p != root and hops < 64:
            p, hops = parent.get(p), hops + 1
        if p == root:
            found[pid] = t
    return found


def tree_cpu_s(root: int) -> float:
    """CPU seconds (user + system) so far of the processes descended from ``root`` (not root)."""
    return sum(descendants(root).values())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m exo_bench.panel_browsers", description=__doc__)
    ap.add_argument("--ports", type=int, nargs="+", required=True, help="one page per port on 127.0.0.1")
    ap.add_argument("--seconds", type=float, required=True)
    ap.add_argument("--settle-s", type=float, default=2.0, help="seconds between loading the pages and counting")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--viewport", default="1920x1080", help="each page's size in px, WIDTHxHEIGHT (a clinic's monitor)")
    args = ap.parse_args(argv)
    try:
        width, height = check_viewport(args.viewport)
    except ValueError as err:
        ap.error(f"--viewport {err}")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=args.chromium, args=CHROMIUM_FLAGS)
        try:
            pages = []
            for port in args.ports:
                page = browser.new_page(viewport={"width": width, "height": height})
                page.add_init_script(COUNT_UPDATES_JS)
                page.goto(f"http://127.0.0.1:{port}")
                pages.append(page)
            # A page that connects is first sent the state so far (viser replays it): wait until
            # each has live updates, then settle, so no replay is counted as updates.
            for p in pages:
                p.wait_for_function("window.__exoTorqueUpdates > 0", timeout=60_000, polling=100)
            pages[0].wait_for_timeout(1000 * args.settle_s)
            print("measuring", flush=True)
            f0 = [p.evaluate(UPDATES_JS) for p in pages]
            s0 = [p.evaluate(SCENE_JS) for p in pages]
            start, c0 = time.monotonic(), tree_cpu_s(os.getpid())
            time.sleep(args.seconds)
            f1 = [p.evaluate(UPDATES_JS) for p in pages]
            s1 = [p.evaluate(SCENE_JS) for p in pages]
            elapsed = time.monotonic() - start
            cpu = tree_cpu_s(os.getpid()) - c0
            updates = sum(b - a for a, b in zip(f0, f1))
            rates = [(b - a) / elapsed for a, b in zip(f0, f1)]
            scene = [(b - a) / elapsed for a, b in zip(s0, s1)]
            got = {
                "rates": rates,
                "scene_rates": scene,
                "browser_cpu_s": cpu,
                "cpu_per_update_s": cpu / max(updates, 1.0),
                "seconds": elapsed,
            }
            print(json.dumps(got), flush=True)
        finally:
            browser.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

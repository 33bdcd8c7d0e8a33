"""Panel benchmark: ``exo bench panel`` prints its figures.

One run, the daemon in real time at 1 kHz on the simulated exo with its Zenoh node,
in ``--rounds`` alternating windows: no panel, then the panel (in its own process, as on
the laptop) with two headless Chromium pages on it, ``--seconds`` of each in all, so that
both meet the same stretches of a shared machine's noise. Prints the panel's server CPU
time per update, the panel updates each browser received per second (counted in the page,
see :mod:`exo_bench.panel_browsers`) and the 3D scene's (the legs move on every update with new
telemetry, as in use), the browsers' CPU per update, and the daemon's deadline
misses with the panel open vs closed (ratio). Here the panel and both browsers share the
daemon's machine (on the exo they run on the laptop). With ``--cpu-split`` (the default on a
machine of 2 or more cores) the exo's part, the daemon's process and the simulated motors
(which stand for hardware), runs on CPU 0 and the laptop's part, the panel and the browsers
and their driver, on the other cores: the nearest this machine comes to the laptop being
another computer. The laptop's part is held there by a cpuset cgroup where one can be made
(:mod:`exo_bench.cpu_confine`: Chromium's software renderer pins its worker threads to every
core, and plain affinity does not stop it); the figures say which. After the misses, the
bench prints what else ran on CPU 0 in each window (kernel time, interrupts, softirqs:
:mod:`exo_bench.cpu_interrupts`). ``--no-cpu-split`` shares every core; ``--nice 10`` lowers the panel's
and the browsers' priority.

Each round has a third window, the control (``--no-control`` leaves it out): no panel, and
the laptop's cores kept as busy by a plain spin (:mod:`exo_bench.cpu_load`) as the panel and its
browsers kept them in that round's open window. Misses that rise as much in the control as
with the panel open are this machine's (a busy sibling core delays the control thread's
wake-ups on a virtual machine), not the panel's: the bench prints both ratios.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

from exo_bench import cpu_interrupts
from exo_bench.cpu_confine import CpuConfinement
from exo_bench.local import free_port
from exo_bench.panel_browsers import check_viewport, process_cpu_s
from exo_bench.realtime_setup import add_realtime_arguments, laptop_side, other_cpus, place_motors
from exo_daemon.assembly import build_daemon
from exo_daemon.control.table_file import load_profile_table
from exo_daemon.network.node import DaemonNode
from exo_daemon.settings import ExoConfig, load_exo_config
from exo_daemon.simulation.backend import SimulatedMotors
from exo_daemon.simulation.walker import Treadmill
from exo_panel.cli import refresh_option_error
from exo_protocol.config_loader import build, to_dict


class _PanelWithBrowsers:
    """The panel in its own process and, in another, headless Chromium with a page on each view."""

    def __init__(
        self, endpoint: str, chromium: str, place: Callable[[], None], tmp: Path, round_no: int, panel_args: list[str], viewport: str
    ) -> None:
        self.port, self.oport = free_port(), free_port()
        self.stats_file = tmp / f"panel-{round_no}.json"
        cmd = [sys.executable, "-m", "exo_panel.cli", "--connect", endpoint, "--port", str(self.port), "--observer-port", str(self.oport),
               "--stats-file", str(self.stats_file), *panel_args]  # fmt: skip

        self.place = place
        log = tmp / f"panel-{round_no}.log"
        with log.open("w") as err:
            self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True, preexec_fn=self.place)
        assert self.proc.stdout is not None
        if not self.proc.stdout.readline():  # the panel prints its address once it serves
            self.proc.wait(timeout=10)
            raise RuntimeError(f"the panel did not start (exit {self.proc.returncode}): {log.read_text().strip()[-500:]}")
        self.chromium = chromium
        self.viewport = viewport
        self.browsers: subprocess.Popen | None = None

    def start_browsers(self, seconds: float) -> None:
        """Open the pages; returns once they have settled and counting begins."""
        cmd = [sys.executable, "-m", "exo_bench.panel_browsers", "--ports", str(self.port), str(self.oport), "--seconds", str(seconds),
               "--chromium", self.chromium, "--viewport", self.viewport]  # fmt: skip
        self.browsers = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, preexec_fn=self.place)
        assert self.browsers.stdout is not None
        line = self.browsers.stdout.readline().strip()
        if line != "measuring":
            raise RuntimeError(f"the browsers did not start (they said {line!r})")

    def rates(self) -> tuple[list[float], list[float], float, float]:
        """Blocks until the browsers have counted: panel updates/s received per page, the 3D
        scene's updates/s per page, the browsers' CPU seconds per update received (both
        pages together), and the CPU the panel and the browsers used per second counted."""
        assert self.browsers is not None and self.browsers.stdout is not None, "start_browsers() first"
        panel0 = process_cpu_s(self.proc.pid)
        line = self.browsers.stdout.readline()  # the browsers' shutdown comes after: close() waits for it
        panel_s = process_cpu_s(self.proc.pid) - panel0
        if not line:
            raise RuntimeError(f"the browsers stopped without their figures (exit {self.browsers.wait(timeout=30)})")
        got = json.loads(line)
        busy = (got["browser_cpu_s"] + panel_s) / max(got["seconds"], 1e-9)
        return got["rates"], got["scene_rates"], got["cpu_per_update_s"], busy

    def close(self, hurry: bool = False) -> dict:
        """Let the browsers finish (``hurry``: stop them now), then stop the panel; its figures."""
        try:
            if self.browsers is not None:
                try:
                    self.browsers.wait(timeout=1 if hurry else 30)
                except subprocess.TimeoutExpired:
                    self.browsers.kill()
                    self.browsers.wait()
        finally:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return json.loads(self.stats_file.read_text()) if self.stats_file.exists() else {}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo bench panel", description=__doc__)
    ap.add_argument("--seconds", type=float, default=30.0,
                    help="seconds measured with the panel closed, as many open, and as many in the control windows")  # fmt: skip
    ap.add_argument("--rounds", type=int, default=3, help="closed / open windows alternate this many times")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--plot-points", type=int, default=400, help="the panel's --plot-points (samples per live-plot series)")
    ap.add_argument("--update-hz", type=float, default=None, help="the panel's --update-hz (default: the panel's own)")
    ap.add_argument("--scene-hz", type=float, default=None, help="the panel's --scene-hz (default: the panel's own)")
    ap.add_argument("--viewport", default="1920x1080", help="each browser page's size in px, WIDTHxHEIGHT")
    ap.add_argument("--control", action=argparse.BooleanOptionalAction, default=True,
                    help="a third window per round: no panel, the laptop's cores as busy as the panel kept them")  # fmt: skip
    ap.add_argument("--nice", type=int, default=0, help="run the panel and the browsers at this niceness (they share our 2 cores)")
    add_realtime_arguments(ap, "the exo's part (daemon, simulated motors) on CPU 0, the laptop's (panel, browsers) on the others")
    args = ap.parse_args(argv)
    why = refresh_option_error(args.update_hz, args.scene_hz, args.plot_points)  # the panel's own rules, before any window
    if why:
        ap.error(why)
    if args.seconds <= 0 or args.rounds < 1:
        ap.error(f"--seconds must be > 0 and --rounds >= 1, got {args.seconds:g} and {args.rounds}")
    try:
        check_viewport(args.viewport)
    except ValueError as err:
        ap.error(f"--viewport {err}")
    if args.control and not args.cpu_split:
        print("(no control window without --cpu-split: the laptop's cores are then the exo's too)", file=sys.stderr)
        args.control = False
    panel_args = ["--plot-points", str(args.plot_points)]
    for flag, value in (("--update-hz", args.update_hz), ("--scene-hz", args.scene_hz)):
        if value is not None:
            panel_args += [flag, f"{value:g}"]
    d = to_dict(load_exo_config())
    d["control"]["realtime_priority"] = args.rt_priority
    others = other_cpus()
    if args.cpu_split:
        d["control"]["cpu_affinity"] = [0]
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    d["network"]["listen"] = [endpoint]
    cfg = build(ExoConfig, d)
    chromium = args.chromium
    window = args.seconds / max(args.rounds, 1)
    counts = {"closed": [0, 0, 0], "open": [0, 0, 0], "control": [0, 0, 0]}  # [misses, ticks, of the misses late starts]
    on_exo_cpu: dict[str, dict[str, int]] = {}  # what ran on CPU 0 besides the exo's threads, per window kind
    window_s: dict[str, float] = {}
    busy: list[float] = []  # the laptop side's CPU share in each open window (cores)
    rates: list[list[float]] = []
    scene_rates: list[list[float]] = []
    cpu_ms: list[float] = []
    browser_ms: list[float] = []
    pushed: list[float] = []
    if args.cpu_split:  # the whole daemon process on CPU 0, as on its own computer: its threads inherit this
        os.sched_setaffinity(0, {0})
    signal.signal(signal.SIGTERM, _interrupted)  # a stop runs every clean-up below, as Ctrl-C does
    # The browsers stand in for browsers on another computer: a cpuset holds them to the laptop's
    # cores, since Chromium's software renderer pins its own threads to every core.
    confinement = CpuConfinement(others) if args.cpu_split else None

    place = laptop_side(confinement, args.nice)

    try:
        with (
            tempfile.TemporaryDirectory() as tmp,
            confinement if confinement is not None else contextlib.nullcontext(),
            build_daemon(cfg, load_profile_table(), SimulatedMotors(cfg, Treadmill(1.0), realtime=True)) as dm,
        ):
            node = DaemonNode(cfg, dm.loop, dm.profile, Path(tmp) / "profiles.yaml").start()
            dm.loop.supervisor.request_assist()
            if args.cpu_split:
                place_motors(dm, {0})  # the motors are the exo's: the laptop's cores stay the laptop's
            if args.nice:  # the browsers too, through a wrapper
                wrapper = Path(tmp) / "chromium-nice"
                wrapper.write_text(f'#!/bin/sh\nexec nice -n {args.nice} {args.chromium} "$@"\n')
                wrapper.chmod(0o755)
                chromium = str(wrapper)
            loop_thread = threading.Thread(target=dm.loop.run, args=(None,), daemon=True)
            loop_thread.start()
            time.sleep(1.0)

            def measured(kind: str, wait):
                """``wait()``, counting the daemon's misses and ticks meanwhile as ``kind``; its result."""
                st = dm.loop.stats
                m0, t0, l0 = st.deadline_misses, st.ticks, st.late_starts
                before, w0 = cpu_interrupts.snapshot(0), time.monotonic()
                result = wait()
                seen = cpu_interrupts.difference(cpu_interrupts.snapshot(0), before)
                window_s[kind] = window_s.get(kind, 0.0) + time.monotonic() - w0
                on_exo_cpu[kind] = {k: on_exo_cpu.get(kind, {}).get(k, 0) + v for k, v in seen.items()}
                counts[kind][0] += st.deadline_misses - m0
                counts[kind][1] += st.ticks - t0
                counts[kind][2] += st.late_starts - l0
                return result

            try:
                for r in range(max(args.rounds, 1)):
                    print(f"round {r + 1}: panel closed {window:g} s ...", file=sys.stderr, flush=True)
                    measured("closed", lambda: time.sleep(window))
                    print(f"round {r + 1}: panel + two browsers {window:g} s ...", file=sys.stderr, flush=True)
                    panel = _PanelWithBrowsers(endpoint, chromium, place, Path(tmp), r, panel_args, args.viewport)
                    hurry = True  # until the window is counted: an interruption stops the browsers at once
                    try:
                        panel.start_browsers(window)
                        page_rates, page_scene, per_update_s, laptop_busy = measured("open", panel.rates)
                        busy.append(laptop_busy)
                        rates.append(page_rates)
                        scene_rates.append(page_scene)
                        browser_ms.append(1e3 * per_update_s)
                        print(
                            f"  browsers received {rates[-1][0]:.1f} and {rates[-1][1]:.1f} updates/s"
                            f" (3D scene {scene_rates[-1][0]:.1f} and {scene_rates[-1][1]:.1f}),"
                            f" {browser_ms[-1]:.1f} ms of their CPU per update",
                            file=sys.stderr,
                            flush=True,
                        )
                        hurry = False
                    finally:
                        pstats = panel.close(hurry)
                    if pstats:
                        cpu_ms.append(pstats.get("cpu_ms_median", float("nan")))
                        pushed.append(pstats.get("updates", 0) / max(pstats.get("seconds", 1), 1e-9))
                    if args.control:
                        cores = sorted(others)
                        share = min(1.0, busy[-1] / len(cores))
                        what = f"round {r + 1}: control, no panel, CPU {cores} {share:.0%} busy {window:g} s ..."
                        print(what, file=sys.stderr, flush=True)
                        measured("control", lambda c=cores, f=share: _spin_on(c, f, window, args.nice))
            finally:
                dm.loop.request_stop()
                loop_thread.join(timeout=10)
                node.close()
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: everything above is cleaned up; no figures from a part-run
        print("exo bench panel: interrupted; no figures", file=sys.stderr)
        return 130
    pct = {k: 100.0 * m / max(t, 1) for k, (m, t, _) in counts.items()}
    arrangement = (
        "the exo on CPU 0 (the daemon's process and the simulated motors), the panel and the browsers on the others,"
        f" held by {confinement.how}"
        if confinement is not None
        else "all on every core"
    )
    c = cfg.control
    extra = f"; control thread SCHED_FIFO {c.realtime_priority}" if c.realtime_priority else ""
    extra += f"; cpu_dma_latency {c.cpu_latency_us} us" if c.cpu_latency_us is not None else ""
    control = f" / {window:g} s control" if args.control else ""
    print(f"\n{arrangement}{extra}; {args.rounds} alternating rounds of {window:g} s closed / {window:g} s open{control}")
    med = sorted(cpu_ms)[len(cpu_ms) // 2] if cpu_ms else float("nan")
    print(f"panel server CPU per update (both views): median {med:.2f} ms; updates pushed {min(pushed, default=0):.1f} /s (slowest round)")
    bmed = sorted(browser_ms)[len(browser_ms) // 2] if browser_ms else float("nan")
    print(f"browsers' CPU per update received (driver and Chromium, {args.plot_points} points per series): median {bmed:.1f} ms")
    slow = [min(r[i] for r in rates) for i in range(2)] if rates else [0.0, 0.0]
    print(f"panel updates received per second (slowest round): browser 1 (panel) {slow[0]:.1f}, browser 2 (observer) {slow[1]:.1f}")
    slow3d = [min(r[i] for r in scene_rates) for i in range(2)] if scene_rates else [0.0, 0.0]
    print(f"3D scene updates received per second (slowest round): browser 1 {slow3d[0]:.1f}, browser 2 {slow3d[1]:.1f}")
    (mc, tc, lc), (mo, to, lo) = counts["closed"], counts["open"]
    print(f"daemon deadline misses at 1 kHz: panel closed {mc}/{tc} ({pct['closed']:.3f} %), open {mo}/{to} ({pct['open']:.3f} %);"
          f" ratio {_ratio(pct['open'], pct['closed'])}; late starts among them {lc} closed, {lo} open")  # fmt: skip
    if args.control:
        mb, tb, lb = counts["control"]
        shares = ", ".join(f"{b:.2f}" for b in busy)
        print(f"control, no panel, the laptop's cores as busy ({shares} cores): {mb}/{tb} ({pct['control']:.3f} %), {lb} late starts;"
              f" open vs control ratio {_ratio(pct['open'], pct['control'])}")  # fmt: skip
    if args.cpu_split and on_exo_cpu:
        _print_exo_cpu(on_exo_cpu, window_s)
    return 0


def _print_exo_cpu(per_window: dict[str, dict[str, int]], seconds: dict[str, float]) -> None:
    """What ran on the exo's CPU 0 besides its threads, per window: kernel time and the most changed counters."""
    kinds = list(per_window)
    times = {w: cpu_interrupts.stat_ms_per_s(per_window[w], seconds[w]) for w in kinds}
    if any(times.values()):
        cols = " / ".join(kinds)
        row = "; ".join(f"{f} " + " / ".join(f"{times[w].get(f, 0.0):.1f}" for w in kinds) for f in ("irq", "softirq", "steal", "system"))
        print(f"on the exo's CPU 0, ms per s ({cols}): {row}")
    changed = cpu_interrupts.most_changed(per_window, seconds)
    if changed:
        row = "; ".join(f"{k} " + " / ".join(f"{r[w]:.0f}" for w in kinds) for k, r in changed)
        print(f"on the exo's CPU 0, most changed per s ({' / '.join(kinds)}): {row}")


def _interrupted(signum: int, _frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def _ratio(a: float, b: float) -> str:
    """``a / b`` to two places; 'n/a' when both are 0, 'inf' when only ``b`` is."""
    if b:
        return f"{a / b:.2f}"
    return "n/a" if not a else "inf"


def _spin_on(cores: list[int], share: float, seconds: float, nice: int) -> None:
    """A :mod:`exo_bench.cpu_load` spin on each of ``cores`` at ``share`` for ``seconds``; returns when they end."""
    procs: list[subprocess.Popen] = []
    try:
        for c in cores:
            cmd = [sys.executable, "-m", "exo_bench.cpu_load", "--share", f"{share:.3f}", "--seconds", f"{seconds:g}"]
            procs.append(subprocess.Popen(cmd, preexec_fn=laptop_side({c}, nice)))
        for p in procs:
            if p.wait(timeout=seconds + 30) != 0:
                raise RuntimeError(f"the control load exited {p.returncode}")
    finally:
        for p in procs:  # none keeps spinning after a failure
            if p.poll() is None:
                p.kill()
                p.wait()


if __name__ == "__main__":
    raise SystemExit(main())

"""``exo demo``: the whole product on the simulated exo, start to finish.

1. The panel starts (URLs printed) and stays up throughout.
2. For each protocol speed (0.6, 1.0, 1.4 m/s): the daemon starts on the simulated
   treadmill at that speed (its own process, CAN frames to the emulated AK80-9s, Zenoh);
   a preference session runs with a simulated wearer (at most 20 votes, ending once
   the recommendation is settled (``protocol.stopping``), then 5 blind validation pairs);
   the recommendation is written into the daemon's profile table (a file in the run
   folder, persisted atomically) and the daemon stops.
3. The daemon walks the outdoor route (slow / normal / fast, 800 m) with speed-adaptive
   assistance from that table, no laptop involved.
4. A summary (VA per speed, tracking RMSE, speed RMSE, deadline misses) is printed and
   written with PNG figures into ``runs/demo-<time>/``, the route's among them
   (``route.png``: true and estimated speed, assistance share, torque error over distance).

Every walk is recorded (laptop-side, over Zenoh) into ``recording.mcap`` in the run folder,
each session and the route marked as a condition; the summary links it (``exo recording
info`` / ``export`` read it).

Simulated time runs faster than real time. ``--vote`` lets a person vote in the panel
instead of the simulated wearer (the treadmill then runs in real time). Ctrl-C stops
every process cleanly; the votes stored so far stay in the run's SQLite store.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from exo_pbbo.session.runner import SessionRunner
from exo_pbbo.session.service import DaemonUnavailable, ServiceSettings, SessionService, SessionStopped
from exo_pbbo.session.store import SessionStore
from exo_pbbo.settings import PbBOConfig, load_pbbo_config
from exo_pbbo.validation import va_in_words
from exo_pbbo.wearers import SimulatedWearer
from exo_protocol import arguments
from exo_protocol.config_loader import ConfigError, build, config_file, to_dict
from exo_protocol.progress_bar import ProgressBar
from exo_protocol.seeds import seed_arg


def _free_port(preferred: int | None = None) -> int:
    for port in ([preferred] if preferred else []) + [0]:
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return s.getsockname()[1]
    raise RuntimeError("no free port")


class Procs:
    """Child processes, stopped with SIGTERM (then killed) on exit, whatever happens."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, cmd: list[str], log: Path) -> subprocess.Popen:
        f = log.open("a")
        p = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, env=os.environ | {"PYTHONUNBUFFERED": "1"}, start_new_session=True)
        self.procs.append(p)
        return p

    def stop(self, p: subprocess.Popen, timeout: float = 15.0) -> int:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if p in self.procs:
            self.procs.remove(p)
        return p.returncode

    def stop_all(self) -> None:
        for p in list(self.procs):
            self.stop(p)


def _exo(*args: str) -> list[str]:
    return [sys.executable, "-m", "exo_protocol.cli", *args]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo demo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=arguments.output_folder, default=None, help="run folder (default runs/demo-<time>)")
    ap.add_argument("--speeds", type=arguments.numbers(gt=0, le=5, unit="m/s"), default=None,
                    help="comma-separated, default from pbbo.yaml (0.6,1.0,1.4)")
    ap.add_argument("--votes", type=int, default=None, help="votes per session (default 20)")
    ap.add_argument("--validation", type=int, default=None, help="validation pairs (default 5)")
    ap.add_argument("--strides", type=int, default=3, help="strides per trial (default 3 in the demo)")
    ap.add_argument("--route-m", type=arguments.number(gt=0, le=100_000, unit="m"), default=800.0)
    ap.add_argument("--wearer-seed", type=seed_arg, default=11, help="the simulated wearers' seed (the i-th speed uses this + i)")
    ap.add_argument("--vote", action="store_true", help="a person votes in the panel (real time) instead of the simulated wearer")
    ap.add_argument("--port", type=arguments.port, default=8080, help="panel port (another free one if busy)")
    ap.add_argument("--no-panel", action="store_true")
    ap.add_argument("--quick", action="store_true", help="a short run: 3 votes, 1 validation pair, 1 stride, 40 m")
    args = ap.parse_args(argv)
    if args.quick:
        args.votes, args.validation, args.strides, args.route_m = args.votes or 3, args.validation or 1, 1, 40.0
    d = to_dict(load_pbbo_config())
    for key, val in (("votes", args.votes), ("validation_pairs", args.validation), ("strides_per_trial", args.strides)):
        if val is not None:
            d["protocol"][key] = val
    try:  # checked before the run folder is made
        cfg = build(PbBOConfig, d)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    speeds = list(args.speeds) if args.speeds else list(cfg.protocol.speeds_mps)
    out = args.out or Path("runs") / time.strftime("demo-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    profiles = out / "profiles.yaml"
    shutil.copy(config_file("profiles.yaml"), profiles)
    endpoint = f"tcp/127.0.0.1:{_free_port(7447)}"
    procs = Procs()
    summary: dict = {"speeds": {}, "run_folder": str(out), "endpoint": endpoint, "validation_pairs": cfg.protocol.validation_pairs}
    stopped = False

    def on_sigint(*_):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_sigint)
    t_start = time.monotonic()
    from exo_protocol.recording.recorder import Recorder
    from exo_protocol.recording.zenoh_recorder import ZenohRecorder

    recorder = Recorder(out / "recording.mcap", metadata={"device_id": "exo1", "recorded_on": "laptop", "demo": "true"}).start()
    zrec = ZenohRecorder(recorder, "exo1", connect=[endpoint]).open()
    try:
        if not args.no_panel:
            pport = _free_port(args.port or None)
            oport = _free_port(args.port + 1 if 0 < args.port < 65535 else None)
            procs.start(_exo("panel", "--connect", endpoint, "--port", str(pport), "--observer-port", str(oport)), out / "panel.log")
            print(f"panel:    http://127.0.0.1:{pport}   (observer, read-only: http://127.0.0.1:{oport})", flush=True)
        print(f"run folder: {out}", flush=True)
        with SessionStore(out / "sessions.db") as store:
            for i, speed in enumerate(speeds):
                daemon_args = ["daemon", "sim", "--listen", endpoint, "--profiles", str(profiles), "--network", "--speed", str(speed),
                               "--duration", "0", "--summary-file", str(out / f"daemon-{speed:g}.json")]  # fmt: skip
                if args.vote:
                    daemon_args += ["--pace", "1"]
                daemon = procs.start(_exo(*daemon_args), out / f"daemon-{speed:g}.log")
                runner = SessionRunner.create(store, "demo-wearer", speed, cfg, seed=i)
                wearer = None if args.vote else SimulatedWearer.random(args.wearer_seed + i)
                label = f"[{speed:.1f} m/s]"
                last = [0.0]

                def progress(st, label=label, last=last):
                    now = time.monotonic()
                    if st.phase == "vote" or st.phase == "done" or now - last[0] > 5:
                        last[0] = now
                        bar = "#" * st.votes_stored + "." * (st.total - st.votes_stored)
                        what = "validation" if st.validation else ("done" if st.phase == "done" else "optimizing")
                        print(f"\r{label} [{bar}] {st.votes_stored}/{st.total} {what:<11}", end="", flush=True)

                svc_settings = ServiceSettings(connect=[endpoint], strides_per_trial=cfg.protocol.strides_per_trial, daemon_wait_s=30)
                recorder.mark_condition("PbBO session", "start", wearer="demo-wearer", speed_mps=speed)
                with SessionService(runner, svc_settings, wearer=wearer, on_progress=progress) as svc:
                    result = svc.run()
                recorder.mark_condition("PbBO session", "end", wearer="demo-wearer", speed_mps=speed)
                print()
                procs.stop(daemon)
                fig = json.loads((out / f"daemon-{speed:g}.json").read_text())
                summary["speeds"][f"{speed:g}"] = {"va": result["va"], "best": result["best"], "session_id": result["session_id"],
                                                   "deadline_misses": fig["deadline_misses"]}  # fmt: skip
                va = va_in_words(result["va"], cfg.protocol.validation_pairs)
                print(f"{label} VA {va}; optimized profile " + ", ".join(f"{v:.1f}" for v in result["best"]), flush=True)
            print(f"[outdoor] walking {args.route_m:g} m (slow / normal / fast) with speed-adaptive assistance ...", flush=True)
            route_json = out / "route.json"
            route = procs.start(
                _exo(
                    "daemon",
                    "sim",
                    "--profiles",
                    str(profiles),
                    "--listen",
                    endpoint,
                    "--route",
                    "--duration",
                    str(args.route_m / 0.6),  # a bound: --until-m ends the walk at the end of the route
                    "--until-m",
                    str(args.route_m),
                    "--summary-file",
                    str(route_json),
                    "--progress-file",
                    str(out / "route.progress"),
                    "--walk-file",
                    str(out / "route-walk.npz"),
                    *(["--network"] if not args.no_panel else []),
                ),  # fmt: skip
                out / "route.log",
            )
            recorder.mark_condition("Outdoor route", "start", wearer="demo-wearer", label=f"{args.route_m:g} m, table assistance")
            _wait_with_progress(route, route_json, out / "route.progress", args.route_m)
            recorder.mark_condition("Outdoor route", "end", wearer="demo-wearer")
            rt = json.loads(route_json.read_text())
            summary["route"] = rt
            from exo_pbbo.session.report import write_report

            try:
                summary["figures"] = [str(p) for p in write_report(store, out)] + [str(_draw_route(out, args.route_m))]
            except (OSError, ValueError) as err:  # a full disk, or the walk's record unreadable: the votes stay in the store
                print(f"\nerror: the figures could not be drawn: {err}; the votes are in {out / 'sessions.db'}", file=sys.stderr)
                return 2
    except KeyboardInterrupt:
        stopped = True
        print("\nstopping: every process is being shut down cleanly ...", file=sys.stderr)
    except (DaemonUnavailable, SessionStopped) as err:
        print(f"\nerror: {err}", file=sys.stderr)
        procs.stop_all()
        return 3
    finally:
        procs.stop_all()
        zrec.close()
        recorder.close()
    summary["recording"] = {"file": "recording.mcap", "messages": recorder.messages, "dropped": recorder.dropped}
    if stopped:
        print(f"stopped; votes so far are in {out / 'sessions.db'}", file=sys.stderr)
        return 130
    summary["wall_s"] = time.monotonic() - t_start
    try:
        _write_summary(summary, out)
    except OSError as err:
        print(f"error: the summary could not be written: {err}; the votes are in {out / 'sessions.db'}", file=sys.stderr)
        return 2
    return 0


def _wait_with_progress(proc: subprocess.Popen, done_file: Path, walked_file: Path, route_m: float) -> None:
    """Wait for the outdoor walk, a bar of the metres walked on the way."""
    bar = ProgressBar(route_m, "m", label="[outdoor]", stream=sys.stdout)
    while proc.poll() is None:
        time.sleep(1.0)
        try:
            walked = float(walked_file.read_text())
        except (OSError, ValueError):
            continue  # not written yet
        bar.update(min(walked, route_m))
    if done_file.exists():  # the walk's own last figure
        bar.update(min(float(json.loads(done_file.read_text())["walked_m"]), route_m))
    bar.close()
    if proc.returncode != 0 or not done_file.exists():
        raise DaemonUnavailable(f"the outdoor walk failed (exit {proc.returncode}); see route.log")


def _draw_route(out: Path, route_m: float) -> Path:
    """The picture of the route's walk (true and estimated speed, the assistance's share, the
    torque error over the distance) from the daemon's ``--walk-file``, as ``route.png``."""
    from exo_daemon.simulation.walk_record import load_walk
    from exo_pbbo.study.walk_plot import draw_walk

    title = f"exo demo: {route_m:g} m slow / normal / fast with speed-adaptive assistance"
    return draw_walk(load_walk(out / "route-walk.npz"), title, out / "route.png")


def _write_summary(s: dict, out: Path) -> None:
    rt = s["route"]
    lines = ["# exo-pbbo demo", "", f"Run folder `{out}`, {s['wall_s']:.0f} s wall.", "", "## Preference sessions (simulated wearer)", "",
             "| speed m/s | VA | optimized [a1 %, b1 Nm, a2 %, b2 Nm, a3 %, b3 Nm] |", "|---|---|---|"]  # fmt: skip
    for v, r in s["speeds"].items():
        lines.append(f"| {float(v):.1f} | {r['va']:.2f} | " + ", ".join(f"{x:.1f}" for x in r["best"]) + " |")
    lines += ["", "## Outdoor route with speed-adaptive assistance", "",
              f"- walked {rt['walked_m']:.0f} m in {rt['ticks'] / 1000:.0f} s (simulated)",
              f"- torque tracking RMSE: estimate vs desired {rt['rmse_estimate_vs_desired_nm']:.3f} Nm,"
              f" true vs desired {rt['rmse_true_vs_desired_nm']:.3f} Nm",
              f"- speed-estimate RMSE {rt['rmse_speed_mps']:.4f} m/s",
              f"- deadline misses {rt['deadline_misses']} (simulated time: the loop's own overruns)",
              f"- faults: {', '.join(rt['faults']) or 'none'}", ""]  # fmt: skip
    rec = s.get("recording")
    if rec:
        lines += ["## Recording", "",
                  f"Every walk above is in [`{rec['file']}`]({rec['file']}) (MCAP, {rec['messages']} messages, {rec['dropped']} dropped):"
                  f" `exo recording info {out / rec['file']}`, `exo recording export {out / rec['file']} --format csv`;"
                  " it opens in Foxglove.", ""]  # fmt: skip
    lines += ["## Figures", ""]
    lines += [f"![{Path(p).name}]({Path(p).name})" for p in s.get("figures", [])]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    (out / "summary.json").write_text(json.dumps(s, indent=1))
    vas = [f"  VA at {float(v):.1f} m/s: {va_in_words(r['va'], s['validation_pairs'])}" for v, r in s["speeds"].items()]
    print("\n".join(["", "SUMMARY", *vas,
                     f"  outdoor route {rt['walked_m']:.0f} m: tracking RMSE {rt['rmse_true_vs_desired_nm']:.3f} Nm (true vs desired),"
                     f" {rt['rmse_estimate_vs_desired_nm']:.3f} Nm (estimate vs desired); speed RMSE {rt['rmse_speed_mps']:.4f} m/s;"
                     f" deadline misses {rt['deadline_misses']}",
                     f"  recording: {out / 'recording.mcap'}",
                     f"  report: {out / 'summary.md'}"]))  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())

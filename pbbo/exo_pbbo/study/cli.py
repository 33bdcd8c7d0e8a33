"""``exo recording`` (record, inspect, export; the heart-rate strap) and ``exo study`` (add data, report).

Every bad input (a corrupt recording, a missing CSV column, a missing body mass) ends the
command with one line ``error: ...`` naming what is wrong, and exit status 2.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys
import threading
import time
from pathlib import Path
from types import FrameType
from typing import Any

from exo_protocol.arguments import device_id, integer, number, numbers, output_file, output_folder
from exo_protocol.progress_bar import ProgressBar
from exo_protocol.seeds import seed_arg

DEFAULT_STUDY = Path("runs/study")


def _wearer(text: str) -> str:
    """argparse type: a wearer of a study (a folder inside it: no way out of it)."""
    from exo_pbbo.study.manifest import wearer_name_problem

    why = wearer_name_problem(text)
    if why:
        raise argparse.ArgumentTypeError(why)
    return text


def _body_mass(text: str) -> float:
    from exo_pbbo.study.manifest import BODY_MASS_KG

    return number(gt=BODY_MASS_KG[0], lt=BODY_MASS_KG[1], unit="kg, a body mass")(text)


def _steady_s(text: str) -> float:
    from exo_pbbo.study.manifest import MAX_STEADY_S

    return number(gt=0, le=MAX_STEADY_S, unit="s")(text)


def _kv(text: str | None, what: str) -> dict[str, str]:
    """``a=b,c=d`` -> {"a": "b", "c": "d"}."""
    if not text:
        return {}
    out = {}
    for part in text.split(","):
        if "=" not in part:
            raise ValueError(f"{what}: expected ROLE=COLUMN pairs separated by commas, got {part!r}")
        k, v = part.split("=", 1)
        out[k.strip()] = v.strip()
    return out


class _Stop:
    """SIGINT / SIGTERM set an event (installed first, so a signal during start-up is a clean stop)."""

    def __init__(self) -> None:
        self.event = threading.Event()
        signal.signal(signal.SIGINT, self._on)
        signal.signal(signal.SIGTERM, self._on)

    def _on(self, _sig: int, _frame: FrameType | None) -> None:
        self.event.set()


# --- exo recording ---------------------------------------------------------------------------
def _hr_thread(address: str | None, replay_file: Path | None, pace: float, bridge: Any, stop: threading.Event,
               retries: int | None = None) -> threading.Thread:  # fmt: skip
    """The heart-rate source (the strap over BLE, or a replay of recorded payloads) on its own asyncio thread."""
    from exo_pbbo.study.heart_rate import read_payloads, replay, stream_strap

    payloads = read_payloads(replay_file) if replay_file is not None else None
    errors: list[BaseException] = []

    def run() -> None:
        async def main() -> None:
            ev = asyncio.Event()

            async def watch() -> None:
                while not stop.is_set():
                    await asyncio.sleep(0.1)
                ev.set()

            watcher = asyncio.create_task(watch())
            try:
                if payloads is not None:
                    await replay(payloads, bridge.on_payload, ev, pace)
                else:
                    assert address is not None
                    await stream_strap(address, bridge.on_payload, ev, max_failures=retries)
            finally:
                watcher.cancel()

        try:
            asyncio.run(main())
        except Exception as err:  # noqa: BLE001 - reported by the command
            errors.append(err)

    th = threading.Thread(target=run, name="exo-hr", daemon=True)
    th.errors = errors  # type: ignore[attr-defined]
    th.start()
    return th


def cmd_record(args: argparse.Namespace, stop: _Stop) -> int:
    """Record every stream of one device until stopped (or ``--duration``)."""
    import zenoh

    from exo_protocol.recording.recorder import Recorder
    from exo_protocol.recording.zenoh_recorder import ZenohRecorder
    from exo_protocol.zenoh_session import make_config

    if args.out.exists() and not args.overwrite:
        raise ValueError(f"{args.out} exists: choose another --out, or --overwrite")
    connect = args.connect or ["tcp/127.0.0.1:7447"]
    conf = make_config("peer", args.listen or ["tcp/127.0.0.1:0"], connect, False, 3000, args.zenoh_config)
    rec = Recorder(args.out, fsync=not args.no_fsync, metadata={"device_id": args.device_id, "recorded_on": "laptop",
                                                                 "connect": ",".join(connect)})  # fmt: skip
    session = zenoh.open(conf)
    hr_bridge = None
    hr_th = None
    try:
        rec.start()
        with ZenohRecorder(rec, args.device_id, session=session) as zr:
            if args.hr or args.hr_replay:
                from exo_pbbo.study.heart_rate import HeartRateBridge

                hr_bridge = HeartRateBridge(session, args.device_id, sensor=args.hr or f"replay {args.hr_replay.name}")
                hr_th = _hr_thread(args.hr, args.hr_replay, args.hr_pace, hr_bridge, stop.event, args.hr_retries)
            print(f"recording device '{args.device_id}' ({', '.join(connect)}) to {args.out}; Ctrl-C stops", flush=True)
            t_end = None if args.duration is None else time.monotonic() + args.duration
            while not stop.event.is_set() and not rec.stopped and (t_end is None or time.monotonic() < t_end):
                stop.event.wait(0.2)
            stop.event.set()
            if hr_th is not None:
                hr_th.join(timeout=5)
            if hr_bridge is not None:  # no more heart-rate puts into this session's own subscribers
                hr_bridge.close()
                hr_bridge = None
            counts = dict(zr.received)
    finally:
        stop.event.set()
        if hr_bridge is not None:
            hr_bridge.close()
        session.close()
        rec.close()
    got = ", ".join(f"{k} {v}" for k, v in counts.items() if v)
    print(f"recorded {rec.messages} messages to {args.out} ({got or 'nothing arrived: is the daemon running, the endpoint right?'});"
          f" dropped {rec.dropped}, refused {rec.rejected}", flush=True)  # fmt: skip
    if rec.stopped:
        print(f"error: {rec.stopped}", file=sys.stderr)
        return 2
    if hr_th is not None and getattr(hr_th, "errors", None):
        print(f"error: heart rate: {hr_th.errors[0]}", file=sys.stderr)  # type: ignore[attr-defined]
        return 2
    return 0


def cmd_info(args: argparse.Namespace, _stop: _Stop) -> int:
    from exo_protocol.recording.reader import describe, info

    print(describe(info(args.file)))
    return 0


def cmd_expand(args: argparse.Namespace, _stop: _Stop) -> int:
    from exo_protocol.recording.expand import expand

    out = args.out or args.file.with_name(args.file.stem + "-expanded.mcap")
    if out.resolve() == args.file.resolve():
        raise ValueError(f"{out}: --out is the file being read: choose another")
    if out.exists() and not args.overwrite:
        raise ValueError(f"{out} exists: choose another --out, or --overwrite")
    st, written = expand(args.file, out)
    how = "cut off: " + st.problem if st.truncated else "not closed"
    note = "" if st.complete else f" (the recording was {how}; expanded what it holds)"
    print(f"wrote {written} messages to {out} from {st.messages} in {args.file}{note}")
    return 0


def cmd_export(args: argparse.Namespace, _stop: _Stop) -> int:
    from exo_protocol.recording.export import export

    out = args.out or args.file.with_name(args.file.stem + f"-{args.format}")
    bar = ProgressBar(max(1, args.file.stat().st_size) / 1e6, "MB read", label="exporting", stream=sys.stderr)
    files, st = export(args.file, out, args.format, progress=lambda s: bar.update(round(s.bytes_read / 1e6, 1)))
    bar.update(bar.total)
    bar.close()
    note = (
        "" if st.complete else f" (the recording was {'cut off: ' + st.problem if st.truncated else 'not closed'}; exported what it holds)"
    )
    print(f"wrote {len(files)} tables to {out}: {', '.join(f.name for f in files)}{note}")
    return 0


def cmd_hr(args: argparse.Namespace, stop: _Stop) -> int:
    """Publish a strap's heart rate on ``exo/<id>/hr`` (or list the straps nearby)."""
    if args.scan:
        from exo_pbbo.study.heart_rate import scan

        try:
            found = asyncio.run(scan(args.scan_s))
        except Exception as err:  # noqa: BLE001 - no adapter, no BlueZ, no permission
            raise ValueError(f"Bluetooth scan failed: {err}") from None
        for addr, name in found:
            print(f"{addr}  {name}")
        if not found:
            print("no heart-rate strap advertising (is it worn? straps sleep without skin contact)")
        return 0
    if not args.address and not args.replay:
        raise ValueError("name the strap's address (exo recording hr --scan lists them), or --replay FILE")
    import zenoh

    from exo_pbbo.study.heart_rate import HeartRateBridge
    from exo_protocol.zenoh_session import make_config

    connect = args.connect or ["tcp/127.0.0.1:7447"]
    session = zenoh.open(make_config("peer", args.listen or ["tcp/127.0.0.1:0"], connect, False, 3000, args.zenoh_config))
    try:

        def show(m: Any) -> None:
            rr = f"  RR {', '.join(f'{r:.3f}' for r in m.rr_s)} s" if m.rr_s else ""
            print(f"{m.bpm} bpm{rr}", flush=True)

        sensor = args.address or f"replay {args.replay.name}"
        bridge = HeartRateBridge(session, args.device_id, sensor=sensor, on_message=show if args.verbose else None)
        th = _hr_thread(args.address, args.replay, args.pace, bridge, stop.event, args.retries)
        print(f"heart rate from {args.address or args.replay} on {bridge.key}; Ctrl-C stops", flush=True)
        t_end = None if args.duration is None else time.monotonic() + args.duration
        while th.is_alive() and not stop.event.is_set() and (t_end is None or time.monotonic() < t_end):
            th.join(0.2)
        stop.event.set()
        th.join(timeout=5)
        bridge.close()
    finally:
        session.close()
    errors = getattr(th, "errors", [])
    if errors:
        raise ValueError(f"heart rate strap {args.address}: {errors[0]}")
    print(f"published {bridge.received} heart-rate notifications ({bridge.rejected} unreadable)")
    return 0


def recording_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="exo recording", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    # parsed by exo_pbbo.study.fetch (recording_main hands it over); listed here for --help
    sub.add_parser("fetch", help="an on-exo recording brought home over Zenoh: resumable, size and SHA-256 checked")

    def net(p: argparse.ArgumentParser) -> None:
        p.add_argument("--connect", action="append", default=None, help="Zenoh endpoint of the daemon (default tcp/127.0.0.1:7447)")
        p.add_argument(
            "--listen",
            action="append",
            default=None,
            help="Zenoh endpoint to listen on too (default an ephemeral loopback port: other laptop programs reach it)",
        )
        p.add_argument("--device-id", type=device_id, default="exo1")
        p.add_argument("--zenoh-config", default=None, help="zenoh JSON5 file (TLS, user/password)")

    run = sub.add_parser("run", help="record every stream of a device over Zenoh into an MCAP file, until Ctrl-C")
    run.add_argument("--out", type=output_file, required=True, help="the MCAP file")
    net(run)
    run.add_argument("--duration", type=number(gt=0), default=None, help="stop after this many seconds")
    run.add_argument("--hr", default=None, metavar="ADDRESS", help="also read this Bluetooth heart-rate strap (published and recorded)")
    run.add_argument("--hr-replay", type=Path, default=None, help="replay recorded heart-rate payloads instead of a strap")
    run.add_argument("--hr-pace", type=number(gt=0), default=1.0, help=argparse.SUPPRESS)
    retries = integer(ge=0)
    run.add_argument("--hr-retries", type=retries, default=None, help="give up on the strap after this many failed connections in a row")
    run.add_argument("--no-fsync", action="store_true", help="do not fsync each chunk (faster, loses more at a power cut)")
    run.add_argument("--overwrite", action="store_true")
    run.set_defaults(func=cmd_record)
    inf = sub.add_parser("info", help="what a recording holds, and whether it was cut off")
    inf.add_argument("file", type=Path)
    inf.set_defaults(func=cmd_info)
    exp = sub.add_parser("export", help="one table per stream, CSV or Parquet")
    exp.add_argument("file", type=Path)
    exp.add_argument("--format", choices=["csv", "parquet"], default="csv")
    exp.add_argument("--out", type=output_folder, default=None, help="folder (default: beside the file, <name>-<format>)")
    exp.set_defaults(func=cmd_export)
    xp = sub.add_parser("expand", help="rewrite a recording (the daemon's /wire/ file) with one message per sample, for Foxglove")
    xp.add_argument("file", type=Path)
    xp.add_argument("--out", type=output_file, default=None, help="the new MCAP file (default: beside it, <name>-expanded.mcap)")
    xp.add_argument("--overwrite", action="store_true")
    xp.set_defaults(func=cmd_expand)
    hr = sub.add_parser("hr", help="publish a Bluetooth heart-rate strap on exo/<id>/hr (the panel shows it, recorders write it)")
    hr.add_argument("address", nargs="?", default=None, help="the strap's Bluetooth address")
    hr.add_argument("--scan", action="store_true", help="list the straps advertising the Heart Rate service")
    hr.add_argument("--scan-s", type=number(gt=0, le=600), default=8.0, help=argparse.SUPPRESS)
    hr.add_argument("--replay", type=Path, default=None, help="publish recorded payloads ('<s> <hex>' lines) instead")
    hr.add_argument("--pace", type=number(gt=0), default=1.0, help="replay this many times faster")
    hr.add_argument("--duration", type=number(gt=0), default=None)
    hr.add_argument("--retries", type=retries, default=None, help="give up after this many failed connections in a row (default: never)")
    hr.add_argument("-v", "--verbose", action="store_true", help="print each reading")
    net(hr)
    hr.set_defaults(func=cmd_hr)
    return ap


# --- exo study -------------------------------------------------------------------------------
def _effects(text: str | None) -> dict[str, float]:
    """``on_vs_off=0.15,hr_on_vs_off=0`` -> {"on_vs_off": 0.15, "hr_on_vs_off": 0.0} (fractions)."""
    out = {}
    for k, v in _kv(text, "--effects").items():
        try:
            f = float(v)
        except ValueError:
            raise ValueError(f"--effects: {k}={v!r} is not a number (a fraction: 0.15 is 15 %)") from None
        if not -0.9 <= f <= 0.9:
            raise ValueError(f"--effects: {k}={f:g} is outside -0.9..0.9 (a fraction: 0.15 is 15 %)")
        out[k] = f
    return out


def cmd_synth(args: argparse.Namespace, _stop: _Stop) -> int:
    """Generate synthetic sessions (one wearer, or ``--subjects N`` of them) and add them to the study."""
    from dataclasses import replace

    import numpy as np

    from exo_pbbo.study.manifest import (
        EmgSource,
        MetabolicSource,
        StudySession,
        check_wearer_name,
        load_manifest,
        relative,
        save_manifest,
        with_session,
    )
    from exo_pbbo.study.synthetic import Effects, SyntheticWearer, generate, group_wearers

    fx = Effects().with_values(**_effects(args.effects))
    speeds = args.speeds
    if args.subjects is None:
        wearers = [SyntheticWearer(args.wearer, args.mass, args.seed)]
    else:
        wearers = group_wearers(args.wearer, args.subjects, args.seed, args.mass)
    for w in wearers:  # every name before any file is written
        check_wearer_name(w.name)
    rng = np.random.default_rng([args.seed, 31])
    m = load_manifest(args.study)
    if args.steady_s is not None:
        m = replace(m, steady_s=args.steady_s)
    for w in wearers:
        sub_fx = fx if args.subjects is None else fx.jittered(args.effect_sd, rng)
        folder = args.study / w.name
        print(f"generating {w.name}: {len(speeds)} speeds x No Exo / Assist Off / Assist On, {args.condition_s:g} s each ...", flush=True)
        bar = ProgressBar(1, "steps", label="synth", stream=sys.stdout)

        def shown(done: int, total: int, what: str, bar: ProgressBar = bar) -> None:
            bar.total = total
            bar.update(done, what)

        s = generate(folder, w, speeds, args.condition_s, args.break_s, effects=sub_fx, emg_format=args.emg_format, progress=shown,
                     sim_hz=args.sim_hz, tau_s=(args.tau_s, args.tau_s) if args.tau_s is not None else (35.0, 30.0))  # fmt: skip
        bar.close()
        sess = StudySession(recording=relative(args.study, s.recording),
                            metabolic=MetabolicSource(file=relative(args.study, s.metabolic), start=s.metabolic_start),
                            emg=EmgSource(file=relative(args.study, s.emg), columns={"RF": "RF", "BF": "BF"}, footswitch="FS",
                                          fs_hz=1000.0 if args.emg_format == "csv" else None, time_column=None,
                                          start=None if args.emg_format == "edf" else "2026-12-16T08:59:30+00:00"),
                            label="synthetic")  # fmt: skip
        m = with_session(m, w.name, sess, w.body_mass_kg)
        save_manifest(args.study, m)
        print(f"wrote {s.recording}, {s.metabolic.name}, {s.emg.name}, {s.hr_payloads.name}; added to {args.study / 'study.yaml'}")
    if args.subjects is not None:
        print("effects put in (group means, % reduction, positive = lower): "
              + ", ".join(f"{k[0]} {k[1]} vs {k[2]} {v:.1f}" for k, v in fx.expected_reductions().items()))  # fmt: skip
    return 0


def cmd_add(args: argparse.Namespace, _stop: _Stop) -> int:
    """Add a session's files (checked now) and/or the body mass of a wearer to the study."""
    from dataclasses import replace

    from exo_pbbo.study.conditions import conditions_from_marks
    from exo_pbbo.study.emg import load_emg
    from exo_pbbo.study.manifest import (
        EmgSource,
        MetabolicSource,
        StudySession,
        WearerEntry,
        load_manifest,
        relative,
        save_manifest,
        with_session,
    )
    from exo_pbbo.study.metabolic import load_breaths
    from exo_pbbo.study.tables import parse_wall
    from exo_protocol.recording import channels as ch
    from exo_protocol.recording.reader import read_topics

    m = load_manifest(args.study)
    if args.steady_s is not None:
        m = replace(m, steady_s=args.steady_s)
    if args.recording is None:
        if args.mass is None:
            raise ValueError("nothing to add: give --recording FILE (with --metabolic / --emg) or --mass KG")
        w = m.wearers.get(args.wearer, WearerEntry())
        save_manifest(args.study, replace(m, wearers={**m.wearers, args.wearer: replace(w, body_mass_kg=args.mass)}))
        print(f"{args.wearer}: body mass {args.mass:g} kg")
        return 0
    data, st = read_topics(args.recording, {ch.CONDITIONS.topic})
    conds = conditions_from_marks(data[ch.CONDITIONS.topic], st.last_ns / 1e9 if st.last_ns else None, str(args.recording))
    met = emg = None
    if args.metabolic is not None:
        cols = _kv(args.metabolic_columns, "--metabolic-columns")
        b = load_breaths(args.metabolic, cols, parse_wall(args.metabolic_start, "--metabolic-start") if args.metabolic_start else None,
                         args.metabolic_units)  # fmt: skip
        met = MetabolicSource(
            file=relative(args.study, args.metabolic), start=args.metabolic_start, columns=cols, units=args.metabolic_units
        )
        print(f"metabolic: {len(b.vo2)} breaths")
    if args.emg is not None:
        cols = _kv(args.emg_columns, "--emg-columns")
        e = load_emg(args.emg, cols or None, args.emg_footswitch, parse_wall(args.emg_start, "--emg-start") if args.emg_start else None,
                     args.emg_fs, args.emg_time_column, args.emg_scale)  # fmt: skip
        emg = EmgSource(file=relative(args.study, args.emg), start=args.emg_start, columns=cols or {k: k for k in e.channels},
                        footswitch=args.emg_footswitch, fs_hz=args.emg_fs, time_column=args.emg_time_column, scale_to_uv=args.emg_scale,
                        offset_s=args.emg_offset)  # fmt: skip
        print(
            f"EMG: {', '.join(e.channels)} at {e.fs:g} Hz, {e.n / e.fs:.0f} s" + (" with a foot switch" if e.footswitch is not None else "")
        )
    sess = StudySession(recording=relative(args.study, args.recording), metabolic=met, emg=emg, label=args.label)
    save_manifest(args.study, with_session(m, args.wearer, sess, args.mass))
    print(f"{args.wearer}: added {args.recording.name} ({len(conds)} conditions: {', '.join(c.key for c in conds)})")
    return 0


def cmd_report(args: argparse.Namespace, _stop: _Stop) -> int:
    from exo_pbbo.study.analysis import analyse_wearer, reductions
    from exo_pbbo.study.report import write_report

    bar = ProgressBar(9, "steps", label="report", stream=sys.stdout)
    bar.update(0, "analysing the recordings")
    wa = analyse_wearer(args.study, args.wearer)
    bar.update(1, "analysed")
    out = args.out or args.study / "reports" / args.wearer
    files = write_report(wa, out, progress=lambda done, _total, what: bar.update(1 + done, what))
    bar.close()
    for r in reductions(wa.results):
        if r.condition == "Assist On" and ("metabolic" in r.measure or "heart" in r.measure or "mean A_t" in r.measure):
            speed = "overground" if r.speed_mps is None else f"{r.speed_mps:g} m/s"
            print(f"  {speed:>10}  {r.measure:<24} Assist On vs {r.baseline:<10} reduction {r.pct:6.1f} %")
    warns = sum(len(s.warnings) for s in wa.sessions)
    print(f"report: {out / 'summary.md'} ({len(files)} files{f', {warns} warnings' if warns else ''})")
    return 0


def cmd_group(args: argparse.Namespace, _stop: _Stop) -> int:
    """The study's results across wearers: statistics, tidy tables, figures."""
    from exo_pbbo.study.manifest import chosen_wearers, load_manifest

    m = load_manifest(args.study)
    if args.paper_group:
        if args.wearers:
            raise ValueError("--paper-group makes its own wearers (AB01-AB05): give no --wearers")
        if args.out is None:
            raise ValueError("--paper-group needs --out FOLDER (it is not the study's report)")
    else:
        wearers = chosen_wearers(m, args.study, [w.strip() for w in args.wearers.split(",") if w.strip()] if args.wearers else None)
    from exo_pbbo.study.group import ASSIST_ON, T_TEST, group_stats, p_text
    from exo_pbbo.study.group_report import write_group_report
    from exo_pbbo.study.synthetic import paper_group
    from exo_pbbo.study.tidy import Curves, study_rows

    bar = ProgressBar(1, "wearers", label="group", stream=sys.stdout)

    def shown(done: int, total: int, what: str) -> None:
        bar.total = total
        bar.update(done, what)

    curves: Curves = {}
    if args.paper_group:
        rows, warns = paper_group(), ["a synthetic group built from the paper's reported means and SDs (exo study group --paper-group)"]
    else:
        rows, warns = study_rows(args.study, wearers, shown, curves)
    bar.close()
    g = group_stats(rows, m.ci_level, m.alpha)
    out = args.out or args.study / "reports" / "group"
    files = write_group_report(g, rows, out, warns, curves=curves)
    print(f"{len(g.wearers)} wearers; reduction = positive (lower than the baseline)")
    for c in g.comparisons:
        if c.condition == ASSIST_ON and c.outcome in ("metabolic_rate", "heart_rate"):
            speed = "overground" if c.speed_mps is None else f"{c.speed_mps:g} m/s"
            print(f"  {speed:>10}  {c.outcome:<15} Assist On vs {c.baseline:<10} reduction {c.mean_pct:6.1f} %"
                  f" [{c.ci_pct[0]:.1f}, {c.ci_pct[1]:.1f}]  n={c.n}  {T_TEST} {p_text(c.p_t_holm)} (Holm)")  # fmt: skip
    print(f"report: {out / 'group.md'} ({len(files)} files{f', {len(warns)} warnings' if warns else ''})")
    return 0


def study_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="exo study", description="A study's outcomes: add each session's files, then report per wearer.")
    sub = ap.add_subparsers(dest="cmd", required=True)

    def folder(p: argparse.ArgumentParser) -> None:
        p.add_argument("--study", type=output_folder, default=DEFAULT_STUDY, help=f"the study folder (study.yaml; default {DEFAULT_STUDY})")

    syn = sub.add_parser("synth", help="generate a synthetic session (recording, metabolic CSV, EMG, heart rate) and add it")
    syn.add_argument("wearer", type=_wearer)
    folder(syn)
    syn.add_argument("--speeds", type=numbers(gt=0, le=3, unit="m/s"), default=(0.6, 1.0, 1.4), help="m/s, comma-separated")
    syn.add_argument("--condition-s", type=number(gt=0, le=3600, unit="s"), default=300.0, help="s per condition (paper: 5 min)")
    syn.add_argument("--break-s", type=number(ge=0, le=3600, unit="s"), default=120.0, help="s standing between conditions")
    syn.add_argument("--steady-s", type=_steady_s, default=None, help="s averaged at the end of each condition (study-wide; paper 180)")
    syn.add_argument("--mass", type=_body_mass, default=72.0, help="kg")
    syn.add_argument("--seed", type=seed_arg, default=1, help="the synthetic recordings' generator")
    syn.add_argument("--emg-format", choices=["edf", "csv"], default="edf")
    syn.add_argument(
        "--subjects",
        type=integer(ge=1, le=200),
        default=None,
        help="make this many wearers WEARER01.. who differ (mass, cost, heart rate, EMG, their effects)",
    )
    syn.add_argument("--effects", default=None, help="fractions put in, e.g. on_vs_off=0.15,hr_on_vs_off=0,emg_on_vs_off_BF=0.1")
    syn.add_argument("--effect-sd", type=number(ge=0, le=0.5), default=0.03, help="with --subjects: SD of each subject's effects")
    syn.add_argument("--sim-hz", type=number(ge=100, le=2000, unit="Hz"), default=500.0, help=argparse.SUPPRESS)
    syn.add_argument("--tau-s", type=number(gt=0, le=300, unit="s"), default=None, help=argparse.SUPPRESS)
    syn.set_defaults(func=cmd_synth)
    add = sub.add_parser("add", help="add a session (recording, metabolic CSV, EMG) or the body mass of a wearer; files are checked first")
    add.add_argument("wearer", type=_wearer)
    folder(add)
    add.add_argument("--mass", type=_body_mass, default=None, help="body mass, kg")
    add.add_argument("--recording", type=Path, default=None, help="the MCAP recording with condition marks")
    add.add_argument("--label", default="")
    add.add_argument("--steady-s", type=_steady_s, default=None, help="s averaged at the end of each condition (study-wide; paper 180)")
    add.add_argument("--metabolic", type=Path, default=None, help="breath-by-breath CSV (time, VO2, VCO2 in mL/min)")
    add.add_argument("--metabolic-start", default=None, help="ISO 8601 wall-clock time of its zero, if its times are relative")
    add.add_argument("--metabolic-columns", default=None, help="time=NAME,vo2=NAME,vco2=NAME (default t, VO2, VCO2)")
    add.add_argument("--metabolic-units", choices=["mL/min", "L/min"], default="mL/min")
    add.add_argument("--emg", type=Path, default=None, help="EMG as EDF or CSV")
    add.add_argument("--emg-columns", default=None, help="MUSCLE=LABEL,... (default: every signal)")
    add.add_argument("--emg-footswitch", default=None, help="the heel-contact signal, if recorded")
    add.add_argument("--emg-start", default=None, help="ISO 8601 wall-clock time of the first sample (a CSV needs it)")
    add.add_argument("--emg-fs", type=number(gt=0, le=100_000, unit="Hz"), default=None, help="Hz, for a CSV without a time column")
    add.add_argument("--emg-time-column", default=None, help="CSV column of seconds")
    add.add_argument("--emg-scale", type=number(gt=0, le=1e9), default=1.0, help="factor to microvolts (1000 for mV)")
    offset = number(ge=-3600, le=3600, unit="s")
    add.add_argument("--emg-offset", type=offset, default=None, help="s added to the EMG clock (default: found by the alignment check)")
    add.set_defaults(func=cmd_add)
    rep = sub.add_parser("report", help="tables, the paper's figures and a summary for one wearer")
    rep.add_argument("wearer", type=_wearer)
    folder(rep)
    rep.add_argument("--out", type=output_folder, default=None, help="folder (default <study>/reports/<wearer>)")
    rep.set_defaults(func=cmd_report)
    grp = sub.add_parser("group", help="the study across wearers: mean, SD, CI, paired tests, tidy tables and figures")
    folder(grp)
    grp.add_argument("--wearers", default=None, help="comma-separated (default: every wearer of the study)")
    grp.add_argument("--out", type=output_folder, default=None, help="folder (default <study>/reports/group)")
    grp.add_argument(
        "--paper-group",
        action="store_true",
        help="instead of the study: five subjects built from the paper's reported means and SDs (needs --out)",
    )
    grp.set_defaults(func=cmd_group)
    return ap


def _main(ap: argparse.ArgumentParser, argv: list[str] | None) -> int:
    stop = _Stop()
    args = ap.parse_args(argv)
    from exo_pbbo.study.tables import InputError
    from exo_protocol.recording.reader import RecordingError
    from exo_protocol.schema import SchemaError

    try:
        return int(args.func(args, stop))
    except (InputError, RecordingError, SchemaError, ValueError, OSError) as err:
        text = str(err).splitlines()[0] if str(err) else type(err).__name__
        print(f"error: {text}", file=sys.stderr)
        return 2


def recording_main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args[:1] == ["fetch"]:  # an on-exo recording brought home: its own options (exo_pbbo.study.fetch)
        from exo_pbbo.study.fetch import main as fetch_main

        return fetch_main(args[1:])
    return _main(recording_parser(), argv)


def study_main(argv: list[str] | None = None) -> int:
    return _main(study_parser(), argv)

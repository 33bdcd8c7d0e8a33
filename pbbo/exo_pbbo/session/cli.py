"""``exo session``: run, resume, list, show, export and report preference sessions; pause and resume a running one."""

from __future__ import annotations

import argparse
import csv
import difflib
import json
import math
import shutil
import signal
import sys
import time
from pathlib import Path

from exo_pbbo.session.daemon_link import LeaseLost
from exo_pbbo.session.runner import Comparison, SessionRunner
from exo_pbbo.session.service import DaemonUnavailable, ServiceSettings, SessionService, SessionStopped
from exo_pbbo.session.store import SessionStore, StoreCorrupt, StoreUnwritable, backups, check_store
from exo_pbbo.settings import PbBOConfig, load_pbbo_config
from exo_pbbo.validation import va_in_words
from exo_pbbo.wearers import KINDS, SimulatedWearer
from exo_protocol import columns, wire
from exo_protocol.arguments import device_id, number, output_file, output_folder, row_id, store_file
from exo_protocol.config_loader import ConfigError, build, to_dict
from exo_protocol.progress_bar import ProgressBar, bar_line
from exo_protocol.seeds import seed_arg
from exo_protocol.zenoh_session import ZenohUnavailable

DEFAULT_STORE = Path("runs/sessions.db")


def _config(args: argparse.Namespace) -> PbBOConfig:
    d = to_dict(load_pbbo_config(args.pbbo_config))
    if args.votes is not None:
        d["protocol"]["votes"] = args.votes
    if args.validation is not None:
        d["protocol"]["validation_pairs"] = args.validation
    if args.strides is not None:
        d["protocol"]["strides_per_trial"] = args.strides
    if getattr(args, "stopping", None) is not None:
        d["protocol"]["stopping"]["rule"] = args.stopping
    return build(PbBOConfig, d)


def _discard_typeahead() -> None:
    """Keys typed while the wearer walked are not a vote: drop them before the question."""
    if not sys.stdin.isatty():
        return
    import select
    import termios

    if select.select([sys.stdin], [], [], 0)[0]:
        termios.tcflush(sys.stdin.fileno(), termios.TCIFLUSH)
        print("(what was typed during the trial is ignored: answer now)")


def _prompt(cur: Comparison) -> str:
    kind = "validation" if cur.kind == "val" else "optimization"
    _discard_typeahead()
    while True:
        try:
            ans = input(f"comparison {cur.idx + 1} ({kind}): which felt better? [a/b/n = no preference, ta/tb = try again] ")
        except EOFError:  # Ctrl-D: stop here, as Ctrl-C does
            raise SessionStopped() from None
        ans = ans.strip().lower()
        choice = {"a": "A", "b": "B", "n": "none", "ta": "tryA", "tb": "tryB"}.get(ans)
        if choice:
            return choice
        print("please answer a, b, n, ta or tb")


def _check_speed(cfg: PbBOConfig, speed: float) -> None:
    p = cfg.protocol
    if not (math.isfinite(speed) and p.min_speed_mps <= speed <= p.max_speed_mps):
        raise ValueError(
            f"--speed {speed} m/s is outside the protocol's range [{p.min_speed_mps:g}, {p.max_speed_mps:g}] m/s"
            " (protocol.min_speed_mps / max_speed_mps in pbbo.yaml)"
        )


def _known_wearer(store: SessionStore, name: str, add: bool) -> None:
    """``ValueError`` unless ``name`` is a wearer in the store (a typo must not make a new one)."""
    why = wire.wearer_problem(name)
    if why or not name:
        raise ValueError(f"--wearer: {why or 'a wearer needs a name'}")
    try:
        store.wearer(name)
    except KeyError:
        if add:
            store.add_wearer(name)
            print(f"new wearer {name} (add body mass and more with `exo wearer edit {name}`)")
            return
        close = difflib.get_close_matches(name, [w.name for w in store.wearers()], n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"no wearer {name!r}{hint}: `exo wearer add {name}` first, or pass --add-wearer") from None


def cmd_run(args: argparse.Namespace) -> int:
    cfg = _config(args)
    if args.speed is None:
        args.speed = 1.0
        print("--speed not given: the session is at 1.0 m/s (set the treadmill to it, or pass --speed)", flush=True)
    _check_speed(cfg, args.speed)
    p = cfg.protocol
    wearer = None
    if args.simulated_wearer is not None:
        wearer = SimulatedWearer.random(args.simulated_wearer, kind=args.wearer_kind)
    settings = ServiceSettings(
        device_id=args.device_id,
        connect=args.connect or ["tcp/127.0.0.1:7447"],
        strides_per_trial=p.strides_per_trial,
        zenoh_config=args.zenoh_config,
        take_over=args.take_over,
        speed_margin_mps=p.speed_margin_mps,
        speed_strides=p.speed_strides,
        walking_budget_s=p.walking_budget_s,
        break_s=p.break_s,
        walking_budget_per=p.walking_budget_per,
        break_assist=p.break_assist,
        break_resume=p.break_resume,
        accept_min_va=p.accept_min_va,
    )

    bar = ProgressBar(1, "votes", stream=sys.stdout)
    redraw = bar.tty and not args.prompt  # a redrawn line would cut through the prompt's question

    said: list[str] = [""]  # the stopping rule's line last printed

    def progress(st: wire.SessionState) -> None:
        if args.quiet:
            return
        if st.stopping and st.stopping != said[0] and st.phase in ("starting", "vote", "done"):
            said[0] = st.stopping
            print(("\n" if redraw else "") + "  " + st.stopping, flush=True)
        bar.total = st.total
        what = st.phase.replace("trial_", "walking ") + (" (validation)" if st.validation else "")
        if redraw:
            strides = f" {max(0, st.strides_walked - st.strides_settle)}/{st.strides_needed - st.strides_settle} strides"
            bar.update(st.votes_stored, what + (strides if st.phase.startswith("trial_") else ""))
            if st.phase == "done":
                bar.close()
        elif st.phase in ("vote", "done"):
            print("  " + bar_line(st.votes_stored, st.total, "votes", time.monotonic() - bar.t0, note=what), flush=True)

    runner: SessionRunner | None = None
    with SessionStore(args.store) as store, SessionService(None, settings, wearer, _prompt if args.prompt else None, progress) as svc:
        terminated: list[bool] = []

        def on_sigterm(*_: object) -> None:  # as Ctrl-C: stop at the next wait, votes kept
            terminated.append(True)
            svc.stop()

        signal.signal(signal.SIGTERM, on_sigterm)
        try:
            if args.resume is None:
                _known_wearer(store, args.wearer, args.add_wearer)
            svc.wait_for_daemon()  # before any session row is written: no empty session for an exo that is not there
            wearer = store.session(args.resume)["wearer"] if args.resume is not None else args.wearer
            try:
                svc.hold_exo(wearer)  # one session per exo: refused, naming the holder, while another runs
            except ValueError as err:
                print(f"error: {err}", file=sys.stderr)
                return 4
            sid = args.resume if args.resume is not None else (store.latest_running(args.wearer, args.speed) if not args.new else None)
            if sid is not None:
                runner = SessionRunner(store, sid)
                print(
                    f"resuming session {sid} ({runner.info['wearer']}, {runner.info['speed_mps']} m/s): {runner.votes_stored} votes stored"
                )
            else:
                runner = SessionRunner.create(store, args.wearer, args.speed, cfg, seed=args.seed)
                print(
                    f"new session {runner.session_id}: {args.wearer} at {args.speed} m/s, {runner.n_opt} votes + {runner.n_val} validation"
                )
            svc.s.strides_per_trial = runner.config.protocol.strides_per_trial
            svc.attach(runner)
            result = svc.run()
        except DaemonUnavailable as err:
            print(f"error: {err}", file=sys.stderr)
            return 3
        except LeaseLost as err:
            stored = runner.votes_stored if runner is not None else 0
            print(
                f"error: the session no longer holds the exo ({err}); {stored} votes stored, resume with the same command", file=sys.stderr
            )
            return 4
        except StoreUnwritable as err:
            stored = runner.votes_stored if runner is not None else 0
            print(f"error: the vote could not be stored: {err}; {stored} votes are stored, resume with the same command", file=sys.stderr)
            return 2
        except (KeyboardInterrupt, SessionStopped):
            stored = runner.votes_stored if runner is not None else 0
            print(f"\nstopped: {stored} votes stored; run the same command again to resume", file=sys.stderr)
            return 143 if terminated else 130
        finally:
            svc.let_go()
            if args.timings_file:
                args.timings_file.write_text(json.dumps(svc.timings))
    va, pairs = result["va"], runner.n_val if runner is not None else 0
    if runner is not None and runner.stop_state.stop:
        print(runner.stopping_text)
    print(f"session {result['session_id']} done: VA {va_in_words(va, pairs)}")
    print("optimized profile [a1 %, b1 Nm, a2 %, b2 Nm, a3 %, b3 Nm]: " + ", ".join(f"{v:.1f}" for v in result["best"]))
    print(result["message"])
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    with SessionStore(args.store) as store:
        rows = store.sessions(args.wearer)
    col = max([16, *(columns.width(s["wearer"]) for s in rows)])
    print(f"{'id':>4} {columns.ljust('wearer', col)} {'speed':>6} {'status':<8} {'votes':>5} {'VA':>5}")
    for s in rows:
        va = "" if s["va"] is None else f"{s['va']:.2f}"
        print(f"{s['id']:>4} {columns.ljust(s['wearer'], col)} {s['speed_mps']:>6.2f} {s['status']:<8} {s['votes']:>5} {va:>5}")
    return 0


def _session_dump(store: SessionStore, sid: int) -> dict:
    info = store.session(sid)
    votes = [v.__dict__ for v in store.votes(sid)]
    return info | {"votes": votes}


def cmd_show(args: argparse.Namespace) -> int:
    with SessionStore(args.store) as store:
        print(json.dumps(_session_dump(store, args.id), indent=1))
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    with SessionStore(args.store) as store:
        data = _session_dump(store, args.id)
    out = args.out or Path(f"session-{args.id}.{args.format}")
    if args.format == "json":
        out.write_text(json.dumps(data, indent=1))
    else:
        with out.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["session", "wearer", "speed_mps", "idx", "kind", *[f"a_{n}" for n in "a1 b1 a2 b2 a3 b3".split()],
                        *[f"b_{n}" for n in "a1 b1 a2 b2 a3 b3".split()], "pref", "optimized_is_a", "created"])  # fmt: skip
            for v in data["votes"]:
                w.writerow([data["id"], data["wearer"], data["speed_mps"], v["idx"], v["kind"], *v["x_a"], *v["x_b"], v["pref"],
                            "" if v["optimized_is_a"] is None else int(v["optimized_is_a"]), v["created"]])  # fmt: skip
    print(f"wrote {out.resolve()}" + ("" if args.out else " (no --out: into the current folder)"))
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    """Check the store as it would be checked on open; name its backups."""
    why = check_store(args.store)
    found = backups(args.store)
    if why is not None:
        print(f"session store {args.store} cannot be trusted: {why}", file=sys.stderr)
        print(f"backups: {', '.join(map(str, found)) if found else 'none'}", file=sys.stderr)
        return 2
    if not args.store.exists():
        print(f"{args.store}: no store yet (a session makes it)")
        return 0
    with SessionStore(args.store) as store:
        rows = store.sessions()
    print(f"{args.store}: OK, {len(rows)} sessions, {sum(r['votes'] for r in rows)} votes; backups: {len(found)}")
    return 0


def cmd_restore(args: argparse.Namespace) -> int:
    """Put a backup back in place of the store; the store it replaces is kept beside it."""
    why = check_store(args.backup)
    if why is not None or not args.backup.is_file():
        print(f"error: backup {args.backup} cannot be used: {why or 'no such file'}", file=sys.stderr)
        return 2
    store = args.store
    if store.exists():
        aside = store.with_name(f"{store.name}.damaged-{time.strftime('%Y%m%d-%H%M%S')}")
        store.rename(aside)
        for extra in ("-wal", "-shm"):
            Path(f"{store}{extra}").unlink(missing_ok=True)
        print(f"kept the store it replaces as {aside}")
    shutil.copyfile(args.backup, store)
    print(f"restored {store} from {args.backup}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from exo_pbbo.session.report import write_report

    bar = ProgressBar(0, "sessions", label="report", stream=sys.stderr)

    def shown(done: int, total: int) -> None:
        bar.total = total
        bar.update(done)

    with SessionStore(args.store) as store:
        paths = write_report(store, args.out, args.id, progress=shown)
    if bar.total:  # some session was drawn
        bar.update(bar.total)
        bar.close()
    for p in paths:
        print(f"wrote {p}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo session", description=__doc__)
    ap.add_argument("--store", type=store_file, default=DEFAULT_STORE, help=f"SQLite file (default {DEFAULT_STORE})")
    sub = ap.add_subparsers(dest="cmd", required=True)
    run = sub.add_parser("run", help="run a session (or resume the wearer's unfinished one at that speed)")
    run.add_argument("--wearer", required=True)
    run.add_argument("--speed", type=float, default=None, help="treadmill speed of the session, m/s (default 1.0, said when used)")
    run.add_argument("--seed", type=seed_arg, default=0, help="the optimizer's seed (proposals depend only on it and the votes)")
    run.add_argument("--new", action="store_true", help="start a new session even if one is unfinished")
    run.add_argument("--add-wearer", action="store_true", help="add the wearer if the store has no such wearer yet")
    run.add_argument("--take-over", action="store_true", help="take the exo from a session whose laptop is known to be gone")
    run.add_argument(
        "--resume", type=row_id, default=None, help="go on with this stored session id (a running, paused one: `exo session resume`)"
    )
    run.add_argument("--simulated-wearer", type=seed_arg, default=None, metavar="SEED", help="a simulated wearer votes")
    run.add_argument("--wearer-kind", choices=KINDS, default="rmse")
    run.add_argument("--prompt", action="store_true", help="type the votes at a prompt (else: the panel)")
    run.add_argument("--votes", type=int, default=None)
    run.add_argument(
        "--stopping",
        choices=("settled", "fixed"),
        default=None,
        help="when the optimization votes end (default: pbbo.yaml's protocol.stopping.rule): settled, or always --votes (the paper)",
    )
    run.add_argument("--validation", type=int, default=None)
    run.add_argument("--strides", type=int, default=None, help="strides per trial")
    run.add_argument("--device-id", type=device_id, default="exo1")
    run.add_argument("--connect", action="append", default=None, help="daemon/router endpoint (default tcp/127.0.0.1:7447)")
    run.add_argument("--zenoh-config", default=None)
    run.add_argument("--pbbo-config", type=Path, default=None)
    run.add_argument("--quiet", action="store_true")
    run.add_argument("--timings-file", type=output_file, default=None, help=argparse.SUPPRESS)
    lst = sub.add_parser("list", help="list sessions")
    lst.add_argument("--wearer", default=None)
    show = sub.add_parser("show", help="one session with its votes, as JSON")
    show.add_argument("id", type=row_id)
    exp = sub.add_parser("export", help="export a session's votes")
    exp.add_argument("id", type=row_id)
    exp.add_argument("--format", choices=["json", "csv"], default="json")
    exp.add_argument("--out", type=output_file, default=None)
    sub.add_parser("check", help="check the store (as on every open) and list its backups")
    res = sub.add_parser("restore", help="put a backup back in place of the store (the replaced store is kept)")
    res.add_argument("backup", type=Path)
    rep = sub.add_parser("report", help="PNG figures like the paper's (profiles over iterations, validation, per-speed)")
    rep.add_argument("--id", type=row_id, default=None, help="one session (default: all)")
    rep.add_argument("--out", type=output_folder, default=Path("runs/report"))
    controls = (("resume", "un-pause the running session (after a fault: once the exo is reset)"), ("pause", "pause the running session"))
    for op, words in controls:
        ctl = sub.add_parser(
            op,
            help=f"{words}, as the panel's button does",
            description=f"{words[0].upper()}{words[1:]}, as the panel's button does."
            + (" A stored session that is not running goes on with `exo session run --resume ID`." if op == "resume" else ""),
        )
        if op == "pause":
            ctl.add_argument("--assist", choices=("off", "table"), default="off", help="what assists meanwhile (default off: no torque)")
        ctl.add_argument("--device-id", type=device_id, default="exo1", help="the exo whose session it is (default exo1)")
        ctl.add_argument("--connect", action="append", default=None, help="daemon/router endpoint (default tcp/127.0.0.1:7447)")
        ctl.add_argument("--zenoh-config", default=None)
        ctl.add_argument("--wait", type=number(gt=0, le=60), default=5.0, help="s to listen for what the session did (default 5)")
    args = ap.parse_args(argv)
    if args.cmd in ("resume", "pause"):
        from exo_pbbo.session import control_cli

        return control_cli.run(args)
    try:
        commands = {"run": cmd_run, "list": cmd_list, "show": cmd_show, "export": cmd_export, "report": cmd_report}
        return (commands | {"check": cmd_check, "restore": cmd_restore})[args.cmd](args)
    except (StoreCorrupt, StoreUnwritable) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyError as err:  # no such session or wearer: its message, without the quotes of a KeyError
        print(f"error: {err.args[0] if err.args else err}", file=sys.stderr)
        return 2
    except (ConfigError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # a report or export that cannot be written after all (the disk, a folder removed)
        print(f"error: {err}", file=sys.stderr)
        return 2
    except ZenohUnavailable as err:
        print(f"error: {err}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    raise SystemExit(main())

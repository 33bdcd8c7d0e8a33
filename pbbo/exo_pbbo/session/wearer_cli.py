"""``exo wearer``: the wearers of an exo, their records and their profile tables.

A wearer is a record in the session store (name, body mass, height, age, sex, notes; the
body mass is what the metabolic analysis divides by). The daemon keeps one profile table per
wearer, by name, and assists with the selected wearer's (``select``). A session writes its
wearer's row at its speed when it ends and becomes the accepted result there; an earlier
session at that speed stays stored beside it, and ``accept ID`` makes it the row again.

Commands that reach the daemon (``select``, ``accept``, the table in ``show``) are refused
while a session of another holder has the exo (the daemon names it).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from exo_pbbo.session.store import WEARER_FIELDS, SessionStore, StoreCorrupt, StoreUnwritable
from exo_pbbo.settings import load_pbbo_config
from exo_protocol import columns, wire
from exo_protocol.arguments import device_id, row_id, store_file
from exo_protocol.zenoh_session import NoAnswer, ZenohUnavailable, ask, is_alive, open_zenoh

DEFAULT_STORE = Path("runs/sessions.db")


def _fields(args: argparse.Namespace) -> dict[str, object]:
    out: dict[str, object] = {}
    for key in WEARER_FIELDS:
        value = getattr(args, key, None)
        if value is not None:
            out[key] = value
    if "mass_kg" in out and not 10 <= float(out["mass_kg"]) <= 300:  # type: ignore[arg-type]
        raise ValueError(f"--mass {out['mass_kg']} kg is not a body mass (10 to 300 kg)")
    if "height_m" in out and not 0.5 <= float(out["height_m"]) <= 2.5:  # type: ignore[arg-type]
        raise ValueError(f"--height {out['height_m']} m is not a height (0.5 to 2.5 m)")
    if "age_years" in out and not 0 <= int(out["age_years"]) <= 120:  # type: ignore[call-overload]
        raise ValueError(f"--age {out['age_years']} is not an age (0 to 120 years)")
    return out


class Daemon:
    """A short Zenoh client to the daemon for one command."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.keys = wire.keys(args.device_id)
        self.z = open_zenoh("client", [], args.connect or ["tcp/127.0.0.1:7447"], False, 3000, args.zenoh_config)
        if not is_alive(self.z, self.keys.alive, 3.0):
            self.z.close()
            raise NoAnswer(f"no daemon '{args.device_id}' answers: is it running, is --connect right?")

    def ask(self, key: str, msg: wire.Message) -> wire.Message:
        return wire.decode(ask(self.z, getattr(self.keys, key), wire.encode(msg)))

    def __enter__(self) -> Daemon:
        return self

    def __exit__(self, *exc: object) -> None:
        self.z.close()


def _refused(reply: wire.Message) -> str | None:
    if isinstance(reply, wire.Reply) and not reply.ok:
        return reply.error
    if isinstance(reply, wire.Table) and not reply.ok:
        return reply.error
    return None


def cmd_list(store: SessionStore, args: argparse.Namespace) -> int:
    wearers = store.wearers()
    col = max([20, *(columns.width(w.name) for w in wearers)])
    print(f"{columns.ljust('wearer', col)} {'mass kg':>7} {'height m':>8} {'age':>4} {'sex':<4} {'sessions':>8}  accepted speeds")
    for w in wearers:
        sessions = store.sessions(w.name)
        accepted = sorted(s["speed_mps"] for s in sessions if s["accepted"])
        mass = "" if w.mass_kg is None else f"{w.mass_kg:.1f}"
        height = "" if w.height_m is None else f"{w.height_m:.2f}"
        age = "" if w.age_years is None else str(w.age_years)
        speeds = ", ".join(f"{v:g}" for v in accepted)
        print(f"{columns.ljust(w.name, col)} {mass:>7} {height:>8} {age:>4} {w.sex or '':<4} {len(sessions):>8}  {speeds}")
    return 0


def cmd_add(store: SessionStore, args: argparse.Namespace) -> int:
    why = wire.wearer_problem(args.name)
    if why or not args.name:
        raise ValueError(why or "a wearer needs a name")
    w = store.add_wearer(args.name, **_fields(args))
    print(f"added wearer {w.name}")
    return 0


def cmd_edit(store: SessionStore, args: argparse.Namespace) -> int:
    w = store.update_wearer(args.name, **_fields(args))
    print(f"updated wearer {w.name}")
    return 0


def cmd_show(store: SessionStore, args: argparse.Namespace) -> int:
    w = store.wearer(args.name)
    print(f"wearer {w.name}: mass {w.mass_kg or '-'} kg, height {w.height_m or '-'} m, age {w.age_years or '-'}, sex {w.sex or '-'}")
    if w.notes:
        print(f"  notes: {w.notes}")
    print(f"  {'session':>7} {'speed':>6} {'status':<8} {'votes':>5} {'VA':>5}  accepted")
    for s in store.sessions(w.name):
        va = "" if s["va"] is None else f"{s['va']:.2f}"
        print(f"  {s['id']:>7} {s['speed_mps']:>6.2f} {s['status']:<8} {s['votes']:>5} {va:>5}  {'yes' if s['accepted'] else ''}")
    for c in store.conditions(w.name):
        when = time.strftime("%Y-%m-%d %H:%M", time.localtime(c["started"]))
        print(f"  condition {c['name']} ({c['mode']}, {c['planned_s']:.0f} s) {when}: {c['outcome']}")
    if args.offline:
        return 0
    try:
        with Daemon(args) as d:
            table = d.ask("table", wire.TableGet(wearer=w.name))
    except (NoAnswer, ZenohUnavailable) as err:
        print(f"  (the daemon's table not shown: {err})")
        return 0
    if isinstance(table, wire.Table):
        if not table.rows:
            print("  the daemon has no table for this wearer yet: the default table assists them")
        for r in table.rows:
            print(f"  daemon row {r.speed_mps:g} m/s: " + ", ".join(f"{v:.1f}" for v in r.params))
    return 0


def cmd_select(store: SessionStore, args: argparse.Namespace) -> int:
    name = "" if args.none else args.name
    if name:
        store.wearer(name)  # a known wearer only
    with Daemon(args) as d:
        reply = d.ask("wearer", wire.WearerSelect(wearer=name))
    why = _refused(reply)
    if why:
        print(f"refused: {why}", file=sys.stderr)
        return 1
    print(f"selected {name or 'no wearer (the default table)'}: assistance uses {'their' if name else 'the default'} table")
    return 0


def cmd_accept(store: SessionStore, args: argparse.Namespace) -> int:
    info = store.session(args.session)
    if info["status"] != "done" or info["best"] is None:
        raise ValueError(f"session {args.session} is not finished: only a finished session's profile can be accepted")
    wearer, speed, va = info["wearer"], info["speed_mps"], info["va"]
    replaces = store.row_in_words(wearer, speed)
    if store.accepted(wearer, speed) == args.session:
        print(f"session {args.session}'s profile is {wearer}'s row at {speed:g} m/s already: nothing changed")
        return 0
    floor = load_pbbo_config(args.pbbo_config).protocol.accept_min_va
    if va is not None and va < floor and not args.confirm:
        print(
            f"refused: session {args.session} was validated at VA {va:.2f}, below {floor:g} (protocol.accept_min_va); "
            f"it would replace {replaces}. Pass --confirm to accept it anyway",
            file=sys.stderr,
        )
        return 1
    with Daemon(args) as d:
        reply = d.ask("table", wire.TableSet(wearer=wearer, speed_mps=speed, params=wire.Profile.of(info["best"])))
    why = _refused(reply)
    if why:
        print(f"refused: {why}", file=sys.stderr)
        return 1
    store.accept(args.session)
    va_words = f", VA {va:.2f}" if va is not None else ""
    print(
        f"{wearer}'s row at {speed:g} m/s is session {args.session}'s profile{va_words}: "
        + ", ".join(f"{v:.1f}" for v in info["best"])
        + f"; it replaces {replaces}"
    )
    return 0


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="exo wearer", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--store", type=store_file, default=DEFAULT_STORE, help=f"SQLite file (default {DEFAULT_STORE})")
    daemon = argparse.ArgumentParser(add_help=False)  # the commands that reach the daemon
    daemon.add_argument("--device-id", type=device_id, default="exo1")
    daemon.add_argument("--connect", action="append", default=None, help="the daemon's or a router's endpoint (default tcp/127.0.0.1:7447)")
    daemon.add_argument("--zenoh-config", default=None)
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("list", help="every wearer, with their accepted speeds")

    def record(p: argparse.ArgumentParser) -> None:
        p.add_argument("name")
        p.add_argument("--mass", dest="mass_kg", type=float, default=None, help="body mass, kg")
        p.add_argument("--height", dest="height_m", type=float, default=None, help="m")
        p.add_argument("--age", dest="age_years", type=int, default=None, help="years")
        p.add_argument("--sex", default=None, choices=["F", "M", "X"])
        p.add_argument("--notes", default=None)

    record(sub.add_parser("add", help="a new wearer"))
    record(sub.add_parser("edit", help="change a wearer's record"))
    show = sub.add_parser("show", help="a wearer's record, sessions, conditions and the daemon's table for them", parents=[daemon])
    show.add_argument("name")
    show.add_argument("--offline", action="store_true", help="do not ask the daemon for the table")
    sel = sub.add_parser("select", help="make a wearer's table the one the exo assists with", parents=[daemon])
    who = sel.add_mutually_exclusive_group(required=True)
    who.add_argument("name", nargs="?")
    who.add_argument("--none", action="store_true", help="no wearer: the default table")
    acc = sub.add_parser("accept", help="make a finished session's profile its wearer's row at its speed", parents=[daemon])
    acc.add_argument("session", type=row_id)
    acc.add_argument("--confirm", action="store_true", help="accept a session validated below protocol.accept_min_va")
    acc.add_argument("--pbbo-config", type=Path, default=None, help="the laptop's pbbo.yaml (for protocol.accept_min_va)")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    commands = {"list": cmd_list, "add": cmd_add, "edit": cmd_edit, "show": cmd_show, "select": cmd_select, "accept": cmd_accept}
    try:
        if args.cmd in ("add", "edit"):
            _fields(args)  # a bad record is refused before the store is opened (or made)
        with SessionStore(args.store) as store:
            return commands[args.cmd](store, args)
    except (KeyError, ValueError, StoreCorrupt, StoreUnwritable) as err:
        print(f"error: {str(err).strip(chr(39)) if isinstance(err, KeyError) else err}", file=sys.stderr)
        return 2
    except (NoAnswer, ZenohUnavailable) as err:
        print(f"error: {err}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    raise SystemExit(main())

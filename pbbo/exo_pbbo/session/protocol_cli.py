"""``exo protocol run``: a study's timed conditions, one after another, as the paper compares them.

A protocol file (``config/protocol.yaml``) lists the conditions, each with a mode:

* ``none``: no exo (it is taken off): the daemon commands no torque;
* ``transparent``: the exo worn, zero interaction torque (the paper's Assist Off): the
  controller carries the exo's own inertia and friction;
* ``table``: assistance from the wearer's own table at the walking speed (Assist On);
* ``off``: the exo worn, no motor torque.

For each condition the command holds the exo (the session lease, so no session can change
the assistance meanwhile), switches the daemon, asks the clinician to confirm when the exo
has to come off or go on (``--no-prompt`` for a scripted run), then counts down: a line in
the terminal, a ``protocol_state`` for the panel every second, and start and end marks in
the session store and on ``exo/<id>/study/condition`` (every recording writes them). Ctrl-C
or SIGTERM ends the condition under way as ``stopped``, lets the exo go and exits; a lease
lost to another session (a take-over) ends it as ``interrupted`` and says so. A condition a
run could not close (the process was killed) is closed as ``interrupted`` by the next run for
that wearer, which names it: its data up to the kill is in the recordings, and a condition is
run whole or not at all, so it is never resumed part way.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from exo_pbbo.session.daemon_link import DaemonLink, DaemonUnavailable, LeaseLost
from exo_pbbo.session.store import SessionStore, StoreCorrupt, StoreUnwritable
from exo_protocol import wire
from exo_protocol.arguments import integer, store_file
from exo_protocol.config_loader import ConfigError, config_file, load_yaml, setting
from exo_protocol.recording.marks import ConditionMarker
from exo_protocol.zenoh_session import ZenohUnavailable, open_zenoh

DEFAULT_STORE = Path("runs/sessions.db")
APPLY_MODE = {"none": "off", "off": "off", "transparent": "transparent", "table": "table"}


@dataclass(frozen=True)
class ConditionSpec:
    name: str = setting(max_len=64, doc='e.g. "No Exo", "Assist Off", "Assist On"')
    mode: str = setting(choices=("none", "transparent", "table", "off"), doc="what the daemon does meanwhile")
    duration_s: float = setting(gt=0, le=7200, doc="s")
    speed_mps: float | None = setting(None, gt=0, le=3.0, doc="m/s on the treadmill (default: the protocol's)")

    def validate(self) -> None:
        if not self.name.strip():
            raise ConfigError("name", "a condition needs a name (it marks the recordings and the store)")
        if any(not c.isprintable() for c in self.name):
            raise ConfigError("name", f"a condition's name must be printable text, got {self.name!r}")


@dataclass(frozen=True)
class ProtocolFile:
    conditions: list[ConditionSpec] = setting(max_len=50)
    speed_mps: float | None = setting(1.0, gt=0, le=3.0, doc="m/s, the treadmill's speed (null: overground)")

    def validate(self) -> None:
        if not self.conditions:
            raise ConfigError("conditions", "a protocol needs at least one condition")
        names = [c.name.strip().casefold() for c in self.conditions]
        for i, n in enumerate(names):
            if n in names[:i]:
                raise ConfigError(f"conditions[{i}].name", f"{self.conditions[i].name!r} is named twice: each condition needs its own name")


class Stop(Exception):
    """Ctrl-C or SIGTERM: end the condition under way as stopped."""


def _prompt(text: str, ask: bool) -> None:
    if not ask:
        print(text, flush=True)
        return
    try:
        input(f"{text} Press Enter when done. ")
    except EOFError:
        raise Stop() from None


def run(args: argparse.Namespace, protocol: ProtocolFile, store: SessionStore) -> int:
    keys = wire.keys(args.device_id)
    z = open_zenoh("peer", ["tcp/127.0.0.1:0"], args.connect or ["tcp/127.0.0.1:7447"], False, 3000, args.zenoh_config)
    link = DaemonLink(z, keys, 5.0)
    current: tuple[int, ConditionSpec, float] | None = None  # (store id, spec, speed) of the condition under way
    try:
        deadline = time.monotonic() + 5.0
        while not link.is_alive(0.5):
            if time.monotonic() > deadline:
                raise DaemonUnavailable(f"no daemon '{args.device_id}' at {', '.join(args.connect or ['tcp/127.0.0.1:7447'])} within 5 s")
        link.identify()
        link.acquire(f"protocol on {socket.gethostname()} (pid {os.getpid()})", args.wearer, 0, args.take_over)
        for stale in store.close_running_conditions(args.wearer, "interrupted"):  # no other run holds the exo now
            started = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(stale["started"]))
            print(f"note: condition {stale['name']!r} started {started} was left running by a run that ended without closing it"
                  " (killed): closed as interrupted, not resumed; run it again if it is needed", flush=True)  # fmt: skip
        link.command("wearer", wire.WearerSelect(wearer=args.wearer))
        pub = z.declare_publisher(keys.protocol_state)
        total = len(protocol.conditions)

        def state(i: int, spec: ConditionSpec, left: float, phase: str, message: str = "") -> None:
            speed = spec.speed_mps if spec.speed_mps is not None else protocol.speed_mps
            msg = wire.ProtocolState(wearer=args.wearer, index=i, total=total, condition=spec.name, mode=spec.mode,
                                     duration_s=spec.duration_s, remaining_s=max(0.0, left), phase=phase, speed_mps=speed,
                                     message=message[: wire.MAX_TEXT])  # fmt: skip
            pub.put(wire.encode(msg))

        with ConditionMarker(z, args.device_id, wearer=args.wearer) as marks:
            worn = True
            for i, spec in enumerate(protocol.conditions):
                speed = spec.speed_mps if spec.speed_mps is not None else protocol.speed_mps
                link.check_lease()
                mode = APPLY_MODE[spec.mode]
                link.command("apply", wire.Apply(mode=mode, label=f"protocol: {spec.name}"))
                if mode != "off":
                    link.command("state", wire.StateRequest(op="assist"))
                state(i, spec, spec.duration_s, "waiting", f"next: {spec.name}")
                if spec.mode == "none" and worn:
                    _prompt(f"[{i + 1}/{total}] {spec.name}: take the exo off the wearer (no torque now).", args.prompt)
                    worn = False
                elif spec.mode != "none" and not worn:
                    _prompt(f"[{i + 1}/{total}] {spec.name}: put the exo on the wearer.", args.prompt)
                    worn = True
                on_treadmill = f" at {speed:g} m/s" if speed else ""
                _prompt(f"[{i + 1}/{total}] {spec.name} ({spec.mode}){on_treadmill}, {spec.duration_s:g} s: the wearer walks.", args.prompt)
                cid = store.start_condition(args.wearer, spec.name, spec.mode, speed, spec.duration_s)
                current = (cid, spec, speed or 0.0)
                marks.start(spec.name, speed_mps=speed, planned_s=spec.duration_s, label=f"{i + 1} of {total}")
                end = time.monotonic() + spec.duration_s
                last_line = -1
                while (left := end - time.monotonic()) > 0:
                    link.check_lease()
                    state(i, spec, left, "running")
                    if int(left) // args.every != last_line:
                        last_line = int(left) // args.every
                        print(f"  {spec.name}: {left:5.0f} s left", flush=True)
                    time.sleep(min(1.0, left))
                marks.end(spec.name, speed_mps=speed)
                store.end_condition(cid, "done")
                current = None
                state(i, spec, 0.0, "done" if i == total - 1 else "running", f"{spec.name} done")
            link.command("apply", wire.Apply(mode="off", label="protocol done"))
            print(f"protocol done: {total} conditions for {args.wearer}")
        return 0
    except Stop:
        if current is not None:
            cid, spec, speed = current
            store.end_condition(cid, "stopped")
            with ConditionMarker(z, args.device_id, wearer=args.wearer) as marks:
                marks.end(spec.name, speed_mps=speed or None, label="stopped")
        print("\nstopped: the condition under way is marked stopped", file=sys.stderr)
        return 130
    except LeaseLost as err:
        what = "no condition was under way"
        if current is not None:
            cid, spec, speed = current
            store.end_condition(cid, "interrupted")
            with ConditionMarker(z, args.device_id, wearer=args.wearer) as marks:
                marks.end(spec.name, speed_mps=speed or None, label="interrupted: lease lost")
            what = f"condition {spec.name!r} is marked interrupted"
        print(f"error: the protocol no longer holds the exo ({err}); {what}", file=sys.stderr)
        return 4
    finally:
        link.release()
        z.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo protocol", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a protocol of timed conditions for one wearer")
    r.add_argument("--wearer", required=True)
    r.add_argument("--protocol", type=Path, default=None, help="protocol YAML (default: the config folder's protocol.yaml)")
    r.add_argument("--store", type=store_file, default=DEFAULT_STORE)
    r.add_argument("--device-id", default="exo1")
    r.add_argument("--connect", action="append", default=None)
    r.add_argument("--zenoh-config", default=None)
    r.add_argument("--take-over", action="store_true", help="take the exo from a session whose laptop is known to be gone")
    r.add_argument("--no-prompt", dest="prompt", action="store_false", help="do not wait for Enter between steps")
    r.add_argument("--every", type=integer(ge=1, le=3600), default=30, help="s between countdown lines")
    args = ap.parse_args(argv)

    def stop(*_: object) -> None:
        raise Stop()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    try:
        protocol = load_yaml(ProtocolFile, args.protocol or config_file("protocol.yaml"))
        if not args.store.exists():  # no store, no wearer: refused without making an empty store
            raise KeyError(f"no wearer {args.wearer!r}: the session store {args.store} does not exist yet (`exo wearer add` makes it)")
        with SessionStore(args.store) as store:
            store.wearer(args.wearer)
            return run(args, protocol, store)
    except ConfigError as err:
        print(f"config error: {err}", file=sys.stderr)
        return 2
    except (KeyError, StoreCorrupt, StoreUnwritable) as err:
        print(f"error: {err.args[0] if isinstance(err, KeyError) and err.args else err}", file=sys.stderr)
        return 2
    except ValueError as err:  # the daemon refused: the exo is held by a session, a fault
        print(f"error: {err}", file=sys.stderr)
        return 4
    except (DaemonUnavailable, ZenohUnavailable) as err:
        print(f"error: {err}", file=sys.stderr)
        return 3
    except Stop:
        print("\nstopped", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())

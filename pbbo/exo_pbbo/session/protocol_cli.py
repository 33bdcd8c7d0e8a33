"""``exo protocol run``: a study's timed conditions, one after another, as the paper compares them.

A protocol file (``config/protocol.yaml``) lists the conditions, each with a mode:

* ``none``: no exo (it is taken off): the daemon commands no torque;
* ``transparent``: the exo worn, zero interaction torque (the paper's Assist Off): the
  controller carries the exo's own inertia and friction;
* ``table``: assistance from the wearer's own table at the walking speed (Assist On);
* ``off``: the exo worn, no motor torque.

The day (:mod:`~exo_pbbo.session.protocol_plan`): every condition at each of ``speeds_mps``,
one speed block after another, in a fixed or a randomized order (per wearer, its seed printed
and stored with the run in the session store's ``protocol_runs``), with a counted-down rest
(``rest_s``, ``block_rest_s``) before each condition but the first, the exo off meanwhile.
``--plan`` prints the day without running it.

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
from pathlib import Path
from typing import Any

from exo_pbbo.session.daemon_link import DaemonLink, DaemonUnavailable, LeaseLost
from exo_pbbo.session.protocol_plan import ConditionSpec, ProtocolFile, Step, fresh_seed, needs_seed, plan, total_s, walking_s, wearer_seed
from exo_pbbo.session.store import SessionStore, StoreCorrupt, StoreUnwritable
from exo_protocol import wire
from exo_protocol.arguments import device_id, integer, store_file
from exo_protocol.config_loader import ConfigError, config_file, load_yaml
from exo_protocol.recording.marks import ConditionMarker
from exo_protocol.zenoh_session import ZenohUnavailable, open_zenoh

__all__ = ["ConditionSpec", "ProtocolFile", "describe_plan", "main", "run"]

DEFAULT_STORE = Path("runs/sessions.db")
APPLY_MODE = {"none": "off", "off": "off", "transparent": "transparent", "table": "table"}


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


def _seed(args: argparse.Namespace, protocol: ProtocolFile) -> int | None:
    """The run's seed: ``--seed``, else the file's mixed with the wearer's name, else a fresh one; None if nothing is drawn."""
    if not needs_seed(protocol):
        return None
    if args.seed is not None:
        return int(args.seed)
    return fresh_seed() if protocol.seed is None else wearer_seed(protocol.seed, args.wearer)


def describe_plan(protocol: ProtocolFile, steps: list[Step], seed: int | None) -> str:
    """The plan as the lines printed before a run starts."""
    blocks = ", ".join("overground" if v is None else f"{v:g}" for v in dict.fromkeys(s.speed_mps for s in steps))
    order = f"conditions {protocol.condition_order}, speeds {protocol.speed_order}" + ("" if seed is None else f" (seed {seed})")
    head = (f"plan: {len(steps)} conditions at {blocks} m/s; {order}; {walking_s(steps) / 60:.1f} min walking,"
            f" {total_s(steps) / 60:.1f} min with rests")  # fmt: skip
    lines = [head] + [f"  {s.index + 1:>2}. {s.name} ({s.mode}){_at(s.speed_mps)}, {s.duration_s:g} s"
                      + (f" after {s.rest_s:g} s rest" if s.rest_s else "") for s in steps]  # fmt: skip
    return "\n".join(lines)


def _at(speed: float | None) -> str:
    return f" at {speed:g} m/s" if speed else ""


def run(args: argparse.Namespace, protocol: ProtocolFile, store: SessionStore) -> int:
    keys = wire.keys(args.device_id)
    seed = _seed(args, protocol)
    steps = plan(protocol, seed or 0)
    z = open_zenoh("peer", ["tcp/127.0.0.1:0"], args.connect or ["tcp/127.0.0.1:7447"], False, 3000, args.zenoh_config)
    link = DaemonLink(z, keys, 5.0)
    current: tuple[int, Step] | None = None  # (store id, step) of the condition under way
    run_id: int | None = None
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
        total = len(steps)
        print(describe_plan(protocol, steps, seed), flush=True)
        run_id = store.start_protocol_run(args.wearer, protocol.condition_order, protocol.speed_order, seed, [s.as_dict() for s in steps])

        def state(step: Step, left: float, phase: str, message: str = "") -> None:
            msg = wire.ProtocolState(wearer=args.wearer, index=step.index, total=total, condition=step.name, mode=step.mode,
                                     duration_s=step.duration_s, remaining_s=max(0.0, left), phase=phase, speed_mps=step.speed_mps,
                                     message=message[: wire.MAX_TEXT])  # fmt: skip
            pub.put(wire.encode(msg))

        def countdown(step: Step, seconds: float, what: str, rest: str = "") -> None:
            """Count ``seconds`` down for ``step``: its run (``rest`` empty) or the rest before it (``rest``: what comes next)."""
            end = time.monotonic() + seconds
            last_line = -1
            while (left := end - time.monotonic()) > 0:
                link.check_lease()
                if rest:
                    state(step, left, "waiting", f"rest: {left:.0f} s, {rest}")  # the panel's "left": the rest's
                else:
                    state(step, left, "running")
                if int(left) // args.every != last_line:
                    last_line = int(left) // args.every
                    print(f"  {what}: {left:5.0f} s left", flush=True)
                time.sleep(min(1.0, left))

        with ConditionMarker(z, args.device_id, wearer=args.wearer) as marks:
            worn = True
            for step in steps:
                i = step.index
                link.check_lease()
                if step.rest_s > 0:
                    link.command("apply", wire.Apply(mode="off", label="protocol: rest"))
                    nxt = f"next: {step.name}{_at(step.speed_mps)}"
                    print(f"[{i + 1}/{total}] rest {step.rest_s:g} s ({nxt})", flush=True)
                    countdown(step, step.rest_s, f"rest ({nxt})", rest=nxt)
                mode = APPLY_MODE[step.mode]
                link.command("apply", wire.Apply(mode=mode, label=f"protocol: {step.name}"))
                if mode != "off":
                    link.command("state", wire.StateRequest(op="assist"))
                state(step, step.duration_s, "waiting", f"next: {step.name}")
                if step.mode == "none" and worn:
                    _prompt(f"[{i + 1}/{total}] {step.name}: take the exo off the wearer (no torque now).", args.prompt)
                    worn = False
                elif step.mode != "none" and not worn:
                    _prompt(f"[{i + 1}/{total}] {step.name}: put the exo on the wearer.", args.prompt)
                    worn = True
                _prompt(f"[{i + 1}/{total}] {step.name} ({step.mode}){_at(step.speed_mps)}, {step.duration_s:g} s: the wearer walks.",
                        args.prompt)  # fmt: skip
                cid = store.start_condition(args.wearer, step.name, step.mode, step.speed_mps, step.duration_s, run_id)
                current = (cid, step)
                label = f"{i + 1} of {total}" + ("" if seed is None else f", seed {seed}")
                marks.start(step.name, speed_mps=step.speed_mps, planned_s=step.duration_s, label=label)
                countdown(step, step.duration_s, step.name)
                marks.end(step.name, speed_mps=step.speed_mps, label=label)
                store.end_condition(cid, "done")
                current = None
                state(step, 0.0, "done" if i == total - 1 else "running", f"{step.name} done")
            link.command("apply", wire.Apply(mode="off", label="protocol done"))
            store.end_protocol_run(run_id, "done")
            print(f"protocol done: {total} conditions for {args.wearer}" + ("" if seed is None else f" (seed {seed})"))
        return 0
    except Stop:
        _close(z, args, store, current, run_id, "stopped", "stopped")
        print("\nstopped: the condition under way is marked stopped", file=sys.stderr)
        return 130
    except LeaseLost as err:
        what = "no condition was under way" if current is None else f"condition {current[1].name!r} is marked interrupted"
        _close(z, args, store, current, run_id, "interrupted", "interrupted: lease lost")
        print(f"error: the protocol no longer holds the exo ({err}); {what}", file=sys.stderr)
        return 4
    finally:
        link.release()
        z.close()


def _close(z: Any, args: argparse.Namespace, store: SessionStore, current: tuple[int, Step] | None, run_id: int | None,
           outcome: str, label: str) -> None:  # fmt: skip
    """End the condition under way (store and mark) and the run as ``outcome``."""
    if current is not None:
        cid, step = current
        store.end_condition(cid, outcome)
        with ConditionMarker(z, args.device_id, wearer=args.wearer) as marks:
            marks.end(step.name, speed_mps=step.speed_mps, label=label)
    if run_id is not None:
        store.end_protocol_run(run_id, outcome)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo protocol", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a protocol of timed conditions for one wearer")
    r.add_argument("--wearer", required=True)
    r.add_argument("--protocol", type=Path, default=None, help="protocol YAML (default: the config folder's protocol.yaml)")
    r.add_argument("--store", type=store_file, default=DEFAULT_STORE)
    r.add_argument("--device-id", type=device_id, default="exo1")
    r.add_argument("--connect", action="append", default=None)
    r.add_argument("--zenoh-config", default=None)
    r.add_argument("--take-over", action="store_true", help="take the exo from a session whose laptop is known to be gone")
    r.add_argument("--no-prompt", dest="prompt", action="store_false", help="do not wait for Enter between steps")
    r.add_argument("--every", type=integer(ge=1, le=3600), default=30, help="s between countdown lines")
    r.add_argument(
        "--seed",
        type=integer(ge=0, le=2**31 - 1),
        default=None,
        help="the seed of a randomized order (default: the file's mixed with the wearer's name; a stored run's: its order again)",
    )
    r.add_argument("--plan", action="store_true", help="print the day's plan and exit (nothing is run or stored)")
    args = ap.parse_args(argv)

    def stop(*_: object) -> None:
        raise Stop()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    try:
        protocol = load_yaml(ProtocolFile, args.protocol or config_file("protocol.yaml"))
        if args.plan:
            seed = _seed(args, protocol)
            print(describe_plan(protocol, plan(protocol, seed or 0), seed))
            if seed is not None and protocol.seed is None and args.seed is None:
                print("(the file gives no seed: each run draws a new one, stored with the run; --seed walks a given order)")
            return 0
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

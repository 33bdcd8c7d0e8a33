"""Deployment benchmark: ``exo bench deploy`` prints what the exo's computer gets and how its
daemon starts, for this checkout and (``--before REV``) for another commit, in one run.

For each source tree (this checkout; the commit ``REV`` of the same repository, taken with
``git archive``):

1. **build**: the wheels of every distribution in the tree (s, wall clock);
2. **install**: what the exo's computer gets, into a clean venv: ``exo-daemon`` alone where the
   tree has a distribution per side, else its one distribution; the venv's size on disk (MB)
   and its packages (count, and the laptop's among them);
3. **start**: ``exo daemon run`` from that venv as the systemd unit starts it (its own
   ``NOTIFY_SOCKET``), against simulated motors in a process of their own over socketcand,
   as on hardware: the time from the process's start to ``READY=1`` (s), then, ``--seconds``
   later, the daemon process's resident memory (MB) and threads; and the same with the
   tree's shipped config (the simulated exo, its motors in a child process);
4. **control** (``--control-s`` > 0): ``exo bench control --parts realtime`` of each tree in
   turn (A B A B ... for ``--control-rounds``), tick compute p99 and deadline misses.

The figures are printed side by side with the ratio after / before; the JSON goes to
``--out/bench_deploy.json``. Machines are noisy: repeat the run and quote medians.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import venv
from dataclasses import dataclass, field
from pathlib import Path
from statistics import median
from typing import Any

import yaml

from exo_bench.local import free_port

#: a tree's distributions per side, in build order (folder -> name); a tree without them has one, at its root
PARTS = {"protocol": "exo-protocol", "daemon": "exo-daemon", "ui": "exo-panel", "pbbo": "exo-pbbo", "bench": "exo-bench"}
LAPTOP_ONLY = ("viser", "matplotlib", "bleak", "playwright", "exo-pbbo", "exo-panel", "exo-bench", "pyarrow")


def _du_mb(path: Path) -> float:
    total = 0
    for root, _dirs, files in os.walk(path):
        for f in files:
            p = os.path.join(root, f)
            if not os.path.islink(p):
                total += os.lstat(p).st_size
    return total / 2**20


@dataclass
class Tree:
    """One source tree and what was measured of it."""

    label: str
    src: Path
    figures: dict[str, Any] = field(default_factory=dict)

    @property
    def per_side(self) -> bool:
        return (self.src / "daemon" / "pyproject.toml").exists()


def export_commit(repo: Path, rev: str, dest: Path) -> Path:
    """The tree of commit ``rev`` of ``repo``, written to ``dest`` (no .git)."""
    dest.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(repo), "archive", rev], capture_output=True, check=True)
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive.stdout, check=True)
    return dest


def copy_checkout(repo: Path, dest: Path) -> Path:
    """This checkout's tracked and untracked files (what ``git ls-files`` lists), links kept."""
    listed = subprocess.run(["git", "-C", str(repo), "ls-files", "-co", "--exclude-standard", "-z"], capture_output=True, check=True)
    for name in filter(None, listed.stdout.decode().split("\0")):
        src, dst = repo / name, dest / name
        if not src.exists() and not src.is_symlink():
            continue
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.is_symlink():
            os.symlink(os.readlink(src), dst)
        else:
            shutil.copy2(src, dst)
    return dest


def build(tree: Tree, out: Path) -> Path:
    """Build the tree's wheels into ``out``; the wall time goes into ``tree.figures``."""
    folders = [tree.src / f for f in PARTS] if tree.per_side else [tree.src]
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), *map(str, folders)],
                         capture_output=True, text=True, cwd=out.parent)  # fmt: skip
    if res.returncode != 0:
        raise RuntimeError(f"{tree.label}: building the wheels failed: {res.stderr[-2000:]}")
    tree.figures["build_s"] = time.perf_counter() - t0
    tree.figures["wheels"] = sorted(p.name for p in out.glob("*.whl"))
    return out


def install_exo_side(tree: Tree, wheels: Path, path: Path) -> Path:
    """A clean venv with what the exo's computer gets; returns its ``bin/``."""
    venv.create(path, with_pip=True, clear=True)
    target = "exo-daemon" if tree.per_side else str(next(wheels.glob("*.whl")))
    t0 = time.perf_counter()
    cmd = [str(path / "bin" / "python"), "-m", "pip", "install", "-q", "--disable-pip-version-check", "--find-links", str(wheels), target]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=path)
    if res.returncode != 0:
        raise RuntimeError(f"{tree.label}: installing failed: {res.stderr[-2000:]}")
    tree.figures["install_s"] = time.perf_counter() - t0
    listed = subprocess.run([str(path / "bin" / "python"), "-m", "pip", "list", "--format", "json"], capture_output=True, text=True)
    names = sorted(d["name"].lower() for d in json.loads(listed.stdout) if d["name"].lower() not in ("pip", "setuptools"))
    tree.figures["venv_mb"] = _du_mb(path)
    tree.figures["packages"] = len(names)
    tree.figures["laptop_packages"] = [n for n in names if n in LAPTOP_ONLY]
    return path / "bin"


class Notify:
    """The end of NOTIFY_SOCKET that systemd holds: when ``READY=1`` arrived (monotonic s)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.settimeout(0.1)
        self.ready_at: float | None = None
        self._stop = False
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop:
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            if b"READY=1" in data and self.ready_at is None:
                self.ready_at = time.monotonic()

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=2)
        self.sock.close()


def _proc_status(pid: int) -> dict[str, float]:
    text = Path(f"/proc/{pid}/status").read_text()
    rss = int(re.search(r"^VmRSS:\s+(\d+) kB", text, re.M).group(1))  # type: ignore[union-attr]
    threads = int(re.search(r"^Threads:\s+(\d+)", text, re.M).group(1))  # type: ignore[union-attr]
    return {"rss_mb": rss / 1024, "threads": threads}


def _children_rss_mb(pid: int) -> float:
    total = 0.0
    kids = Path(f"/proc/{pid}/task/{pid}/children")
    for child in kids.read_text().split() if kids.exists() else []:
        try:
            total += _proc_status(int(child))["rss_mb"]
        except (OSError, AttributeError):
            pass
    return total


def config_folder(tree: Tree, dest: Path, can_port: int | None, zenoh_port: int) -> Path:
    """The tree's shipped config, with the motors over socketcand on ``can_port`` (None: the
    simulated exo as shipped) and Zenoh on ``zenoh_port``."""
    shutil.copytree(tree.src / "config", dest)
    exo = yaml.safe_load((dest / "exo.yaml").read_text())
    if can_port is not None:
        exo["can"] |= {"interface": "socketcand", "channel": "can0", "host": "127.0.0.1", "port": can_port}
        if "motors" in exo:
            exo["motors"] = exo["motors"] | {"backend": "can"}
    exo["network"] |= {"listen": [f"tcp/127.0.0.1:{zenoh_port}"]}
    (dest / "exo.yaml").write_text(yaml.safe_dump(exo, sort_keys=False))
    return dest


def start_daemon(tree: Tree, bin_dir: Path, tmp: Path, seconds: float, motors_exo: Path, hardware: bool) -> dict[str, float]:
    """``exo daemon run`` as the unit starts it; READY=1 time, then RSS and threads ``seconds`` later."""
    tag = "hw" if hardware else "sim"
    can_port = free_port() if hardware else None
    folder = config_folder(tree, tmp / f"{tree.label}-{tag}-config", can_port, free_port())
    motors = None
    if can_port is not None:
        motors = subprocess.Popen([str(motors_exo), "motors", "simulate", "--config", str(folder), "--port", str(can_port)],
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
        assert motors.stdout is not None
        for line in motors.stdout:
            if line.startswith("listening"):
                break
    notify = Notify(tmp / f"{tree.label}-{tag}.sock")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env |= {"EXO_CONFIG_DIR": str(folder), "NOTIFY_SOCKET": str(notify.path), "WATCHDOG_USEC": "2000000", "PYTHONUNBUFFERED": "1"}
    t0 = time.monotonic()
    daemon = subprocess.Popen([str(bin_dir / "exo"), "daemon", "run"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                              env=env, cwd=tmp)  # fmt: skip
    try:
        while notify.ready_at is None and time.monotonic() - t0 < 120 and daemon.poll() is None:
            time.sleep(0.005)
        if notify.ready_at is None:
            raise RuntimeError(f"{tree.label}: the daemon sent no READY=1: {daemon.communicate(timeout=10)[1][-2000:]}")
        ready_s = notify.ready_at - t0
        time.sleep(seconds)
        st = _proc_status(daemon.pid)
        st["children_rss_mb"] = _children_rss_mb(daemon.pid)
        return {"ready_s": ready_s} | st
    finally:
        daemon.terminate()
        try:
            daemon.wait(timeout=20)
        except subprocess.TimeoutExpired:
            daemon.kill()
        notify.close()
        if motors is not None:
            motors.terminate()
            motors.wait(timeout=10)


def control_run(exo_cmd: list[str], seconds: float, out: Path, config: Path | None = None, rt_priority: int = 0) -> dict[str, float]:
    """``exo bench control --parts realtime`` for ``seconds``: tick p99 (us) and misses (%)."""
    out.mkdir(parents=True, exist_ok=True)
    cmd = [*exo_cmd, "bench", "control", "--parts", "realtime", "--realtime-s", str(seconds), "--floor-s", str(seconds / 2),
           "--windows", "2", "--rt-priority", str(rt_priority), "--out", str(out)]  # fmt: skip
    env = os.environ | ({"EXO_CONFIG_DIR": str(config)} if config is not None else {})
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=out, env=env)
    if res.returncode != 0:
        raise RuntimeError(f"exo bench control failed: {res.stderr[-2000:]}")
    rt = json.loads((out / "bench_control.json").read_text())["realtime"]
    return {"tick_p99_us": rt["tick_compute_us_p99"], "tick_median_us": rt["tick_compute_us_median"], "miss_pct": rt["deadline_miss_pct"]}


def measure(tree: Tree, tmp: Path, seconds: float, motors_exo: Path | None) -> Path:
    """Build, install and start ``tree``'s daemon; returns the venv's ``bin/``."""
    print(f"[{tree.label}] building the wheels ...", file=sys.stderr, flush=True)
    wheels = build(tree, tmp / f"{tree.label}-wheels")
    print(f"[{tree.label}] installing what the exo gets ...", file=sys.stderr, flush=True)
    bin_dir = install_exo_side(tree, wheels, tmp / f"{tree.label}-exo-venv")
    motors = motors_exo or bin_dir / "exo"
    print(f"[{tree.label}] the daemon on the hardware path, then on the simulated exo, {seconds:g} s each ...", file=sys.stderr, flush=True)
    tree.figures["hardware"] = start_daemon(tree, bin_dir, tmp, seconds, motors, hardware=True)
    tree.figures["simulated"] = start_daemon(tree, bin_dir, tmp, seconds, motors, hardware=False)
    return bin_dir


def _row(name: str, unit: str, after: float, before: float | None, fmt: str = ".1f") -> str:
    b = "" if before is None else f"{before:>12{fmt}}"
    ratio = "" if before is None or before == 0 else f"{after / before:>8.2f}"
    return f"  {name:<44} {unit:<8} {after:>12{fmt}}{b}{ratio}"


def report(after: Tree, before: Tree | None) -> None:
    a, b = after.figures, before.figures if before else None

    def get(d: dict[str, Any] | None, *path: str) -> float | None:
        cur: Any = d
        for k in path:
            if not isinstance(cur, dict) or k not in cur:
                return None
            cur = cur[k]
        return float(cur) if isinstance(cur, int | float) else None

    head = f"  {'':<44} {'':<8} {after.label:>12}" + (f"{before.label:>12}{'after/before':>14}" if before else "")
    print("\nWhat the exo's computer gets, and its daemon (`exo daemon run` as the unit starts it):")
    print(head)
    rows = [
        ("wheels' build time", "s", ("build_s",), ".1f"),
        ("install into a clean venv", "s", ("install_s",), ".1f"),
        ("the exo's venv on disk", "MB", ("venv_mb",), ".0f"),
        ("packages in it (without pip, setuptools)", "", ("packages",), ".0f"),
        ("start to READY=1, hardware path", "s", ("hardware", "ready_s"), ".2f"),
        ("daemon RSS after the wait, hardware path", "MB", ("hardware", "rss_mb"), ".0f"),
        ("daemon threads, hardware path", "", ("hardware", "threads"), ".0f"),
        ("start to READY=1, simulated exo", "s", ("simulated", "ready_s"), ".2f"),
        ("daemon RSS, simulated exo", "MB", ("simulated", "rss_mb"), ".0f"),
        ("  its motors' child process", "MB", ("simulated", "children_rss_mb"), ".0f"),
        ("daemon threads, simulated exo", "", ("simulated", "threads"), ".0f"),
    ]
    for name, unit, path, fmt in rows:
        va = get(a, *path)
        if va is not None:
            print(_row(name, unit, va, get(b, *path), fmt))
    theirs = f"; {before.label}: {before.figures['laptop_packages'] or 'none'}" if before else ""
    print(f"  laptop packages on the exo: {after.label}: {a['laptop_packages'] or 'none'}{theirs}")
    if "control" in a:
        print("\n`exo bench control --parts realtime`, each round after then before (median over rounds; every round in the JSON):")
        for key, name in (("tick_p99_us", "tick compute p99 (us)"), ("tick_median_us", "tick compute median (us)"),
                          ("miss_pct", "deadline misses (%)")):  # fmt: skip
            va = median(r[key] for r in a["control"])
            vb = median(r[key] for r in b["control"]) if b and "control" in b else None
            print(_row(name, "", va, vb, ".3f" if key == "miss_pct" else ".0f"))


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="exo bench deploy", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", default=None, help="a commit of this repository to measure beside this checkout")
    ap.add_argument("--repo", type=Path, default=Path.cwd(), help="the checkout (default: the current folder)")
    ap.add_argument("--seconds", type=float, default=10.0, help="s the daemon runs before its memory and threads are read")
    ap.add_argument("--control-s", type=float, default=0.0, help="s of `exo bench control --parts realtime` per round (0: none)")
    ap.add_argument("--control-rounds", type=int, default=2)
    ap.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority of the control runs' loop (as on the exo: 50; root)")
    ap.add_argument("--out", type=Path, default=Path("runs/bench"))
    args = ap.parse_args(argv)
    if not (args.repo / ".git").exists():
        ap.error(f"--repo {args.repo}: not a git checkout (the benchmark builds from one)")
    if args.seconds <= 0 or args.control_s < 0 or args.control_rounds < 1:
        ap.error("--seconds must be > 0, --control-s >= 0, --control-rounds >= 1")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    repo = args.repo.resolve()
    with tempfile.TemporaryDirectory(prefix="exo-bench-deploy-") as tmp_name:
        tmp = Path(tmp_name)
        after = Tree("after", copy_checkout(repo, tmp / "after-src"))
        before = Tree(f"before {args.before}", export_commit(repo, args.before, tmp / "before-src")) if args.before else None
        if before:
            before.label = "before"
        after_bin = measure(after, tmp, args.seconds, None)
        if before:
            before_bin = measure(before, tmp, args.seconds, after_bin / "exo")
        if args.control_s > 0:
            after.figures["control"] = []
            if before:
                before.figures["control"] = []
            here = [sys.executable, "-m", "exo_protocol.cli"]
            for i in range(args.control_rounds):
                print(f"[control] round {i + 1} of {args.control_rounds} ...", file=sys.stderr, flush=True)
                after.figures["control"].append(control_run(here, args.control_s, tmp / f"control-after-{i}", None, args.rt_priority))
                if before:
                    before_full = tmp / "before-full-venv"
                    if not before_full.exists():  # the old tree's benchmarks came in its one distribution
                        venv.create(before_full, with_pip=True)
                        subprocess.run([str(before_full / "bin" / "python"), "-m", "pip", "install", "-q", str(before.src)], check=True)
                    before.figures["control"].append(
                        control_run(
                            [str(before_full / "bin" / "exo")],
                            args.control_s,
                            tmp / f"control-before-{i}",
                            before.src / "config",
                            args.rt_priority,
                        )  # fmt: skip
                    )
        del after_bin
        if before:
            del before_bin
    report(after, before)
    args.out.mkdir(parents=True, exist_ok=True)
    out = args.out / "bench_deploy.json"
    out.write_text(json.dumps({"after": after.figures, "before": before.figures if before else None, "args": vars(args)}, indent=1,
                              default=str))  # fmt: skip
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

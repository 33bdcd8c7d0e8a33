"""Keeping a process tree on the laptop's cores, threads that pin themselves included.

``sched_setaffinity`` on a child is inherited by its threads and children, but any thread
may set its own affinity afterwards. Chromium's software renderer (SwiftShader) does: its
worker threads pin themselves to every core, so a browser "placed" on the laptop's cores
still runs part of its rendering on the exo's core. A *cpuset cgroup* bounds whatever its
members ask for, so it is what stands in for "the browsers are on another computer".

:class:`CpuConfinement` makes one (cgroup v1's ``cpuset`` hierarchy, or cgroup v2 with the
``cpuset`` controller at its root), and its :meth:`CpuConfinement.join` is called in each
child's ``preexec_fn``. Where no cpuset can be made (no cgroup file system, not root), it
falls back to plain affinity and :attr:`CpuConfinement.how` says so, so the benchmark's
figures say what they were measured with.
"""

from __future__ import annotations

import errno
import os
import signal
import sys
import time
from pathlib import Path
from types import TracebackType

V1_ROOT = Path("/sys/fs/cgroup/cpuset")
V2_ROOT = Path("/sys/fs/cgroup")


def _cpu_list(cpus: set[int]) -> str:
    return ",".join(str(c) for c in sorted(cpus))


class CpuConfinement:
    """A cpuset cgroup on ``cpus`` for the children that :meth:`join` it; a context manager.

    ``v1_root``/``v2_root``: where to look for the cgroup file systems (tests point them elsewhere).
    """

    def __init__(self, cpus: set[int], name: str | None = None, v1_root: Path = V1_ROOT, v2_root: Path = V2_ROOT) -> None:
        if not cpus:
            raise ValueError("a confinement needs at least one CPU")
        self.cpus = set(cpus)
        self.name = name or f"exo-bench-laptop-{os.getpid()}"
        self.v1_root, self.v2_root = v1_root, v2_root
        self.path: Path | None = None
        self._procs = b""  # the cgroup.procs path, encoded before any fork (join runs in a preexec_fn)
        self._enabled_v2: Path | None = None  # a subtree_control this confinement switched cpuset on in
        self.how = f"affinity only (CPU {_cpu_list(self.cpus)}; a thread that sets its own affinity can leave)"

    def __enter__(self) -> CpuConfinement:
        why = []
        for make in (self._make_v1, self._make_v2):
            try:
                self.path = make()
            except OSError as err:
                why.append(f"{err.strerror or err}" + (f" ({err.filename})" if err.filename else ""))
                continue
            self._procs = os.fsencode(self.path)
            self.how = f"a cpuset cgroup on CPU {_cpu_list(self.cpus)} ({self.path.parent})"
            return self
        self.how += "; no cpuset cgroup: " + "; ".join(why)
        return self

    def _make_v1(self) -> Path:
        if not (self.v1_root / "cpuset.cpus").exists():
            raise FileNotFoundError(2, "no cgroup v1 cpuset hierarchy", str(self.v1_root))
        path = self.v1_root / self.name
        path.mkdir(exist_ok=True)
        try:
            (path / "cpuset.cpus").write_text(_cpu_list(self.cpus))
            (path / "cpuset.mems").write_text((self.v1_root / "cpuset.mems").read_text().strip() or "0")
        except OSError:
            path.rmdir()
            raise
        return path / "cgroup.procs"

    def _make_v2(self) -> Path:
        controllers = self.v2_root / "cgroup.controllers"
        if not controllers.exists() or "cpuset" not in controllers.read_text().split():
            raise FileNotFoundError(2, "no cgroup v2 with the cpuset controller", str(self.v2_root))
        control = self.v2_root / "cgroup.subtree_control"
        if "cpuset" not in control.read_text().split():
            control.write_text("+cpuset")
            self._enabled_v2 = control  # switched off again on exit
        path = self.v2_root / self.name
        path.mkdir(exist_ok=True)
        try:
            (path / "cpuset.cpus").write_text(_cpu_list(self.cpus))
        except OSError:
            path.rmdir()
            raise
        return path / "cgroup.procs"

    @property
    def confined(self) -> bool:
        """True if the children are held by a cpuset, not only by their affinity."""
        return self.path is not None

    def join(self) -> None:
        """Put the calling process (and so its later children and threads) on the CPUs: for a ``preexec_fn``.

        Between fork and exec of a threaded parent only plain system calls are safe, so this
        writes with ``os.open``/``os.write`` to a path encoded beforehand.
        """
        if self._procs:
            fd = os.open(self._procs, os.O_WRONLY)
            try:
                os.write(fd, str(os.getpid()).encode())
            finally:
                os.close(fd)
        os.sched_setaffinity(0, self.cpus)

    def members(self) -> list[int]:
        """The processes in the cgroup now (none without one)."""
        if self.path is None:
            return []
        try:
            return [int(p) for p in self.path.read_text().split()]
        except OSError:
            return []

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        """Remove the cgroup. Members still in it are the bench's own leftovers (a browser whose
        driver was killed): they are killed, since outside it they would run on every core."""
        if self.path is None:
            return
        group = self.path.parent
        deadline = time.monotonic() + 5.0
        while True:
            for pid in self.members():
                if pid == os.getpid():
                    continue
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:  # gone already, or not ours to kill
                    pass
            try:
                group.rmdir()
                break
            except OSError as err:
                if err.errno != errno.EBUSY or time.monotonic() > deadline:  # EBUSY: members still exiting
                    print(f"(the cpuset cgroup {group} could not be removed: {err.strerror}; remove it by hand)", file=sys.stderr)
                    break
                time.sleep(0.05)
        if self._enabled_v2 is not None:
            try:
                self._enabled_v2.write_text("-cpuset")
            except OSError:  # another cgroup uses it now: leave it on
                pass
        self.path = None

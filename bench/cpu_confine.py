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

import os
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
        self.how = f"affinity only (CPU {_cpu_list(self.cpus)}; a thread that sets its own affinity can leave)"

    def __enter__(self) -> CpuConfinement:
        why = []
        for make in (self._make_v1, self._make_v2):
            try:
                self.path = make()
            except OSError as err:
                why.append(f"{err.strerror or err} ({err.filename or ''})".strip())
                continue
            self.how = f"a cpuset cgroup on CPU {_cpu_list(self.cpus)} ({self.path})"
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
        if "cpuset" not in (self.v2_root / "cgroup.subtree_control").read_text().split():
            (self.v2_root / "cgroup.subtree_control").write_text("+cpuset")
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
        """Put the calling process (and so its later children and threads) on the CPUs: for a ``preexec_fn``."""
        if self.path is not None:
            self.path.write_text(str(os.getpid()))
        os.sched_setaffinity(0, self.cpus)

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if self.path is None:
            return
        group = self.path.parent
        parent_procs = group.parent / "cgroup.procs"
        try:
            for pid in group.joinpath("cgroup.procs").read_text().split():  # a straggler goes back to the parent
                parent_procs.write_text(pid)
            group.rmdir()
        except OSError:
            pass
        self.path = None

"""The product as it ships: wheels built from each distribution's folder, installed into clean
virtual environments outside the source tree, one per side.

- the exo's computer: ``exo-daemon`` alone (it brings ``exo-protocol``);
- the laptop: ``exo-pbbo`` (it brings the daemon for the simulated exo, the panel and the protocol).

The wheels are built from a copy of the distributions' folders (with ``config/`` and
``systemd/``, which their package data links to), so that building never writes into the
checkout. Third-party packages come from the package index as a user's ``pip install`` would
take them. Everything is made once per test run (:func:`shipped`), in a temporary folder.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import threading
import venv
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: the distributions' folders, in build order, and what they are
DISTRIBUTIONS = {"protocol": "exo-protocol", "daemon": "exo-daemon", "ui": "exo-panel", "pbbo": "exo-pbbo", "bench": "exo-bench"}
#: what each folder's package data links to
LINKED = ("config", "systemd")


@dataclass(frozen=True)
class Venv:
    """A clean virtual environment with some of the wheels installed."""

    path: Path

    @property
    def python(self) -> Path:
        return self.path / "bin" / "python"

    @property
    def exo(self) -> Path:
        """The installed ``exo`` console script."""
        return self.path / "bin" / "exo"

    def env(self) -> dict[str, str]:
        """An environment for running its commands as a user would: nothing of the checkout on
        the path, the venv's ``bin`` first."""
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
        env["PATH"] = f"{self.path / 'bin'}{os.pathsep}{env.get('PATH', '')}"
        env["PYTHONUNBUFFERED"] = "1"
        return env

    def distributions(self) -> dict[str, str]:
        """Installed distribution name (normalized) -> version."""
        out = subprocess.run(
            [str(self.python), "-c", "import importlib.metadata as m, json; "
             "print(json.dumps({d.metadata['Name'].lower().replace('_', '-'): d.version for d in m.distributions()}))"],
            capture_output=True, text=True, check=True, cwd=self.path,
        )  # fmt: skip
        import json

        found: dict[str, str] = json.loads(out.stdout)
        return found


def build_wheels(out: Path) -> dict[str, Path]:
    """Build every distribution's wheel into ``out``; distribution name -> wheel file."""
    src = out / "src"
    for folder in (*DISTRIBUTIONS, *LINKED):
        ignore = shutil.ignore_patterns("build", "*.egg-info", "__pycache__", ".mypy_cache")
        shutil.copytree(ROOT / folder, src / folder, symlinks=True, ignore=ignore)
    wheels = out / "wheels"
    # built with the test venv's own setuptools (a dev dependency): an isolated build would
    # install setuptools five times over
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels)]
    cmd += [str(src / f) for f in DISTRIBUTIONS]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=out)
    if res.returncode != 0:
        raise RuntimeError(f"building the wheels failed:\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}")
    found = {}
    for name in DISTRIBUTIONS.values():
        match = sorted(wheels.glob(f"{name.replace('-', '_')}-*.whl"))
        if len(match) != 1:
            raise RuntimeError(f"expected one wheel of {name} in {wheels}, found {match}")
        found[name] = match[0]
    return found


def make_venv(path: Path, wheels: Path, *distributions: str) -> Venv:
    """A new virtual environment at ``path`` with ``distributions`` installed from ``wheels``
    (and their third-party dependencies from the index), run from outside the checkout.

    The venv gets no pip of its own: the test venv's pip installs into it (``pip --python``),
    which is what a user's pip does, without copying pip into every venv."""
    venv.create(path, with_pip=False, clear=True)
    env = Venv(path)
    cmd = [sys.executable, "-m", "pip", "--python", str(env.python), "install", "-q", "--disable-pip-version-check"]
    cmd += ["--find-links", str(wheels), *distributions]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=path, env=env.env())
    if res.returncode != 0:
        raise RuntimeError(f"installing {distributions} failed:\n{res.stderr[-3000:]}")
    return env


@dataclass(frozen=True)
class Shipped:
    """The wheels, and a venv per side."""

    folder: Path
    wheels: dict[str, Path]
    exo: Venv  # the exo's computer: exo-daemon alone
    laptop: Venv  # the laptop: exo-pbbo and what it brings


_lock = threading.Lock()
_made: Shipped | None = None


def shipped() -> Shipped:
    """The wheels and both venvs, made on first use in this test run (a minute or so)."""
    global _made
    with _lock:
        if _made is None:
            folder = Path(tempfile.mkdtemp(prefix="exo-shipped-"))
            wheels = build_wheels(folder)
            with ThreadPoolExecutor(max_workers=2) as pool:  # pip waits on the disk as much as on the CPU
                exo = pool.submit(make_venv, folder / "exo-venv", folder / "wheels", "exo-daemon")
                laptop = pool.submit(make_venv, folder / "laptop-venv", folder / "wheels", "exo-pbbo")
                _made = Shipped(folder, wheels, exo.result(), laptop.result())
        return _made


def remove() -> None:
    """Delete what :func:`shipped` made (at the end of the test run)."""
    global _made
    if _made is not None:
        shutil.rmtree(_made.folder, ignore_errors=True)
        _made = None

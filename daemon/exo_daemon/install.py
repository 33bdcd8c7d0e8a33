"""``exo install``: put the daemon in place on the exo's single-board computer.

What it does, each step skipped when already done (so it can be run again after an update):

1. the system group and user ``exo`` (no login shell, no home of its own);
2. the config folder ``/etc/exo-pbbo/`` with the config files the installed distributions
   ship (their package data; ``--config-from DIR`` takes another folder's), an existing file
   kept unless ``--force-config``, owned ``root:exo`` and group-writable, because the daemon
   saves the profile table there;
3. the unit ``/etc/systemd/system/exo-daemon.service`` (shipped in ``exo_daemon``'s package
   data), its ``ExecStart`` pointing at this installation's ``exo`` command;
4. ``systemctl daemon-reload`` (not with ``--root``).

``--root DIR`` installs into ``DIR`` instead of ``/`` (a disk image, or a test). It prints
the next steps: edit ``exo.yaml`` for the hardware, ``exo check-config``, then
``systemctl enable --now exo-daemon``.
"""

from __future__ import annotations

import argparse
import grp
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from importlib import resources
from pathlib import Path

from exo_protocol.config_loader import shipped_config_files

Say = Callable[[str], None]
UNIT_NAME = "exo-daemon.service"
UNIT_EXEC = "/opt/exo-pbbo/.venv/bin/exo"  # the unit file's ExecStart, replaced by the real path


def shipped_unit() -> str:
    """The systemd unit shipped with the daemon (package data)."""
    return resources.files("exo_daemon").joinpath("data", "systemd", UNIT_NAME).read_text()


def _has(root: Path, table: str, name: str) -> bool:
    path = root / "etc" / table
    return path.exists() and any(line.split(":", 1)[0] == name for line in path.read_text().splitlines())


def ensure_user(root: Path, say: Say) -> None:
    extra = [] if root == Path("/") else ["--root", str(root)]
    if _has(root, "group", "exo"):
        say("group exo: present")
    else:
        subprocess.run(["groupadd", *extra, "--system", "exo"], check=True, capture_output=True, text=True)
        say("group exo: created")
    if _has(root, "passwd", "exo"):
        say("user exo: present")
    else:
        cmd = ["useradd", *extra, "--system", "--gid", "exo", "--no-create-home", "--home-dir", "/nonexistent"]
        cmd += ["--shell", "/usr/sbin/nologin", "exo"]
        subprocess.run(cmd, check=True, capture_output=True, text=True)
        say("user exo: created")


def _exo_gid(root: Path) -> int | None:
    for line in (root / "etc" / "group").read_text().splitlines():
        parts = line.split(":")
        if parts[0] == "exo" and len(parts) > 2:
            return int(parts[2])
    try:
        return grp.getgrnam("exo").gr_gid
    except KeyError:
        return None


def install_config(root: Path, source: Path | None, force: bool, say: Say) -> Path:
    """Copy the config files (the shipped ones, or those of the folder ``source``) into ``/etc/exo-pbbo``."""
    folder = root / "etc" / "exo-pbbo"
    folder.mkdir(parents=True, exist_ok=True)
    files = shipped_config_files() if source is None else {p.name: p for p in sorted(source.iterdir()) if p.is_file()}
    for name, src in files.items():
        dst = folder / name
        if dst.exists() and not force:
            say(f"{dst}: kept (--force-config replaces it)")
            continue
        shutil.copyfile(src, dst)
        say(f"{dst}: installed")
    gid = _exo_gid(root)
    if gid is not None and os.geteuid() == 0:
        os.chown(folder, 0, gid)
        for p in folder.iterdir():
            os.chown(p, 0, gid)
    folder.chmod(0o2775)  # the daemon (group exo) saves profiles.yaml and its last good copy here
    for p in folder.iterdir():
        p.chmod(0o664)
    return folder


def install_unit(root: Path, exo_command: Path, say: Say) -> Path:
    text = shipped_unit().replace(UNIT_EXEC, str(exo_command))
    dst = root / "etc" / "systemd" / "system" / UNIT_NAME
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_text(text)
    dst.chmod(0o644)
    say(f"{dst}: installed (ExecStart={exo_command} daemon run)")
    return dst


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo install", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--root", type=Path, default=Path("/"), help="install into this folder instead of / (no daemon-reload)")
    ap.add_argument("--config-from", type=Path, default=None, help="a folder whose config files to install (default: the shipped ones)")
    ap.add_argument("--force-config", action="store_true", help="replace config files that exist")
    ap.add_argument("--no-reload", action="store_true", help="do not run systemctl daemon-reload")
    args = ap.parse_args(argv)

    def say(text: str) -> None:
        print(text, flush=True)

    root = args.root.resolve()
    if not (root / "etc").is_dir():
        print(f"error: {root} has no etc/ folder: is it a system root?", file=sys.stderr)
        return 2
    if os.geteuid() != 0:
        print("error: run as root (it creates a system user and writes under /etc)", file=sys.stderr)
        return 2
    exo_command = Path(sys.executable).with_name("exo")
    try:
        ensure_user(root, say)
        folder = install_config(root, args.config_from, args.force_config, say)
        install_unit(root, exo_command, say)
    except subprocess.CalledProcessError as err:
        print(f"error: {' '.join(err.cmd)} failed: {err.stderr.strip()}", file=sys.stderr)
        return 1
    except OSError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    if root == Path("/") and not args.no_reload:
        subprocess.run(["systemctl", "daemon-reload"], check=False)
        say("systemctl daemon-reload: done")
    say(
        f"next: edit {folder / 'exo.yaml'} for the hardware (motors.backend: can, can.interface: socketcan, can.channel: can0, motor ids),"
        f" run `exo check-config --config {folder}`, then `systemctl enable --now exo-daemon`"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

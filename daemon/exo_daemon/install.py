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
what it installed and kept, then the next steps: edit ``exo.yaml`` for the hardware,
``exo check-config``, then ``systemctl enable --now exo-daemon``.

It runs as root, so it writes nothing through a link: everything is checked first (the
config source, ``etc/group``, and every path it touches under the root: no component a
symbolic link, no file with another hard link, nothing but folders and regular files), and
a refusal changes nothing. The writes themselves then go through folder descriptors opened
with ``O_NOFOLLOW`` component by component, a new file is written beside its place and
renamed over it, and a mode or owner is changed on an open descriptor, never on a path, so
that a link made meanwhile is refused rather than followed.
"""

from __future__ import annotations

import argparse
import os
import secrets
import stat
import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path, PurePosixPath

from exo_protocol.config_loader import shipped_config_files

Say = Callable[[str], None]
UNIT_NAME = "exo-daemon.service"
UNIT_EXEC = "/opt/exo-pbbo/.venv/bin/exo"  # the unit file's ExecStart, replaced by the real path
CONFIG_DIR = PurePosixPath("etc/exo-pbbo")
UNIT_DIR = PurePosixPath("etc/systemd/system")
ACCOUNT_FILES = ("passwd", "group", "shadow", "gshadow")  # what groupadd and useradd change
MAX_CONFIG_BYTES = 16 << 20  # a config file is a few kB: anything this big is not one

_DIR_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
_FILE_FLAGS = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)


class InstallRefused(Exception):
    """The install cannot go on; ``str()`` is one line saying why. Nothing was changed by the step refused."""


@dataclass
class Report:
    """What an install did, for its closing lines."""

    installed: list[str] = field(default_factory=list)
    kept: list[str] = field(default_factory=list)
    accounts: list[str] = field(default_factory=list)


def shipped_unit() -> str:
    """The systemd unit shipped with the daemon (package data)."""
    return resources.files("exo_daemon").joinpath("data", "systemd", UNIT_NAME).read_text()


# --- paths under the root, never through a link ----------------------------------------
def _kind(mode: int) -> str:
    return "a symbolic link" if stat.S_ISLNK(mode) else "a folder" if stat.S_ISDIR(mode) else "not a regular file"


def check_tree(root: Path, rel: PurePosixPath, want: str) -> None:
    """Every component of ``root/rel`` that exists is a real folder (``rel`` itself: ``want``,
    ``"file"`` or ``"dir"``); :class:`InstallRefused` naming the first that is not."""
    at = root
    parts = rel.parts
    for i, name in enumerate(parts):
        at = at / name
        try:
            st = os.lstat(at)
        except FileNotFoundError:
            return
        except OSError as err:
            raise InstallRefused(f"cannot look at {at}: {err.strerror or err}") from None
        last = i == len(parts) - 1
        if stat.S_ISLNK(st.st_mode):
            raise InstallRefused(f"{at} is a symbolic link: refusing to install through it (remove it, or install into another --root)")
        if not last or want == "dir":
            if not stat.S_ISDIR(st.st_mode):
                raise InstallRefused(f"{at} is {_kind(st.st_mode)}, not a folder")
        elif not stat.S_ISREG(st.st_mode):
            raise InstallRefused(f"{at} is {_kind(st.st_mode)}: refusing to replace it")
        elif st.st_nlink > 1:
            raise InstallRefused(f"{at} has {st.st_nlink - 1} other hard link(s): refusing to change a file that lives elsewhere too")


@contextmanager
def open_dir(root: Path, rel: PurePosixPath, create: bool = False, mode: int = 0o755) -> Iterator[int]:
    """A descriptor of the folder ``root/rel``, opened one component at a time with ``O_NOFOLLOW``
    (made, with ``create``): a symbolic link anywhere under the root is refused, never followed."""
    try:
        fd = os.open(root, os.O_RDONLY | os.O_DIRECTORY | getattr(os, "O_CLOEXEC", 0))
    except OSError as err:
        raise InstallRefused(f"cannot open {root}: {err.strerror or err}") from None
    at = root
    try:
        for name in rel.parts:
            at = at / name
            try:
                nxt = os.open(name, _DIR_FLAGS, dir_fd=fd)
            except FileNotFoundError:
                if not create:
                    raise InstallRefused(f"{at}: no such folder") from None
                os.mkdir(name, mode, dir_fd=fd)
                nxt = os.open(name, _DIR_FLAGS, dir_fd=fd)
            except OSError as err:  # ELOOP: a symbolic link; ENOTDIR: a file
                raise InstallRefused(f"{at} is not a folder of its own ({err.strerror or err}): refusing to install through it") from None
            os.close(fd)
            fd = nxt
        yield fd
    finally:
        os.close(fd)


def _open_file(dir_fd: int, name: str, where: Path) -> int:
    """A descriptor of the regular file ``name`` in ``dir_fd`` (not a link, a FIFO, a device, a hard link)."""
    try:
        fd = os.open(name, _FILE_FLAGS, dir_fd=dir_fd)
    except OSError as err:
        raise InstallRefused(f"{where} cannot be opened as a file of its own ({err.strerror or err}): refusing to change it") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode) or st.st_nlink > 1:
        os.close(fd)
        why = _kind(st.st_mode) if not stat.S_ISREG(st.st_mode) else f"hard-linked ({st.st_nlink} names)"
        raise InstallRefused(f"{where} is {why}: refusing to change it")
    return fd


def read_under(root: Path, rel: PurePosixPath) -> str | None:
    """The text of ``root/rel`` (None if it does not exist), read without following a link."""
    with open_dir(root, rel.parent) as dfd:
        try:
            fd = _open_file(dfd, rel.name, root / rel)
        except InstallRefused:
            try:
                os.stat(rel.name, dir_fd=dfd, follow_symlinks=False)
            except FileNotFoundError:
                return None
            raise
        with os.fdopen(fd, "rb") as f:
            raw = f.read(MAX_CONFIG_BYTES + 1)
    if len(raw) > MAX_CONFIG_BYTES:
        raise InstallRefused(f"{root / rel}: larger than {MAX_CONFIG_BYTES >> 20} MiB, not an account or config file")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InstallRefused(f"{root / rel}: not UTF-8 text") from None


def write_under(dir_fd: int, name: str, data: bytes, mode: int, gid: int | None) -> None:
    """Put ``data`` at ``name`` in the folder ``dir_fd``: written beside it, then renamed over it
    (a link there is replaced, not followed); mode and owner set on the new file's descriptor."""
    tmp = f".{name}.{secrets.token_hex(6)}.tmp"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0), 0o600, dir_fd=dir_fd)
    try:
        with os.fdopen(fd, "wb", closefd=False) as f:
            f.write(data)
            f.flush()
            os.fsync(fd)
        if gid is not None:
            os.fchown(fd, 0, gid)
        os.fchmod(fd, mode)
        os.close(fd)
        fd = -1
        os.rename(tmp, name, src_dir_fd=dir_fd, dst_dir_fd=dir_fd)
    except BaseException:
        if fd >= 0:
            os.close(fd)
        try:
            os.unlink(tmp, dir_fd=dir_fd)
        except FileNotFoundError:
            pass
        raise


def _exists(dir_fd: int, name: str) -> bool:
    try:
        os.stat(name, dir_fd=dir_fd, follow_symlinks=False)
        return True
    except FileNotFoundError:
        return False


# --- accounts ------------------------------------------------------------------------------
def exo_gid(text: str | None, where: Path) -> int | None:
    """The gid of group ``exo`` in the text of an ``etc/group`` file (None if it has no such group);
    :class:`InstallRefused` naming the line when that line is not ``exo:x:GID:...``."""
    for n, line in enumerate((text or "").splitlines(), 1):
        parts = line.split(":")
        if parts[0] != "exo":
            continue
        gid = parts[2].strip() if len(parts) > 2 else ""
        if len(parts) < 3 or not gid.isdigit() or not 0 <= int(gid) < 2**32 - 1:
            raise InstallRefused(f"{where} line {n}: group exo has gid {gid!r}, not a number from 0 to 4294967294: fix or remove the line")
        return int(gid)
    return None


def _has(text: str | None, name: str) -> bool:
    return any(line.split(":", 1)[0] == name for line in (text or "").splitlines())


def ensure_user(root: Path, say: Say, report: Report) -> None:
    extra = [] if root == Path("/") else ["--root", str(root)]
    etc = PurePosixPath("etc")
    if _has(read_under(root, etc / "group"), "exo"):
        say("group exo: present")
    else:
        subprocess.run(["groupadd", *extra, "--system", "exo"], check=True, capture_output=True, text=True)
        say("group exo: created")
        report.accounts.append("group exo")
    if _has(read_under(root, etc / "passwd"), "exo"):
        say("user exo: present")
    else:
        cmd = ["useradd", *extra, "--system", "--gid", "exo", "--no-create-home", "--home-dir", "/nonexistent"]
        cmd += ["--shell", "/usr/sbin/nologin", "exo"]
        subprocess.run(cmd, check=True, capture_output=True, text=True)
        say("user exo: created")
        report.accounts.append("user exo")


# --- the steps ------------------------------------------------------------------------------
def config_sources(source: Path | None) -> dict[str, Path]:
    """The config files to install, by name: the shipped ones, or the regular files of the folder ``source``."""
    if source is None:
        return shipped_config_files()
    if not source.exists():
        raise InstallRefused(f"--config-from {source}: no such folder")
    if not source.is_dir():
        raise InstallRefused(f"--config-from {source}: not a folder")
    try:
        files = {p.name: p for p in sorted(source.iterdir()) if p.is_file() and not p.name.startswith(".")}
    except OSError as err:
        raise InstallRefused(f"--config-from {source}: cannot list it ({err.strerror or err})") from None
    if not files:
        raise InstallRefused(f"--config-from {source}: the folder holds no config file")
    return files


def preflight(root: Path, sources: dict[str, Path]) -> int | None:
    """Everything the install will touch, checked before it touches anything; the gid of group
    ``exo`` in the root's ``etc/group``, if it has one. :class:`InstallRefused` says what is wrong."""
    check_tree(root, PurePosixPath("etc"), "dir")
    for name in ACCOUNT_FILES:
        check_tree(root, PurePosixPath("etc") / name, "file")
    gid = exo_gid(read_under(root, PurePosixPath("etc/group")), root / "etc" / "group")
    check_tree(root, CONFIG_DIR, "dir")
    folder = root / CONFIG_DIR
    if folder.is_dir():
        for entry in sorted(os.listdir(folder)):
            check_tree(root, CONFIG_DIR / entry, "dir" if (folder / entry).is_dir() and not (folder / entry).is_symlink() else "file")
    for name in sources:
        check_tree(root, CONFIG_DIR / name, "file")
    check_tree(root, UNIT_DIR / UNIT_NAME, "file")
    for name, src in sources.items():
        try:
            size = src.stat().st_size
        except OSError as err:
            raise InstallRefused(f"config file {src}: cannot read ({err.strerror or err})") from None
        if size > MAX_CONFIG_BYTES:
            raise InstallRefused(f"config file {src} ({name}): larger than {MAX_CONFIG_BYTES >> 20} MiB, not a config file")
    return gid


def install_config(root: Path, sources: dict[str, Path], force: bool, say: Say, report: Report | None = None) -> Path:
    """Copy the config files ``sources`` into ``etc/exo-pbbo`` under ``root``, owned root:exo, group-writable."""
    report = report if report is not None else Report()
    folder = root / CONFIG_DIR
    gid = exo_gid(read_under(root, PurePosixPath("etc/group")), root / "etc" / "group") if os.geteuid() == 0 else None
    with open_dir(root, CONFIG_DIR, create=True) as dfd:
        for name, src in sources.items():
            dst = folder / name
            if _exists(dfd, name) and not force:
                fd = _open_file(dfd, name, dst)  # a file of its own: its mode and owner are set below
                os.close(fd)
                say(f"{dst}: kept (--force-config replaces it)")
                report.kept.append(name)
                continue
            write_under(dfd, name, src.read_bytes(), 0o664, gid)
            say(f"{dst}: installed")
            report.installed.append(str(dst))
        # the daemon (group exo) saves profiles.yaml and its last good copy here: the folder and
        # each regular file in it root:exo, group-writable; set on descriptors, never through a link
        for entry in sorted(os.listdir(dfd)):
            st = os.stat(entry, dir_fd=dfd, follow_symlinks=False)
            if stat.S_ISDIR(st.st_mode):
                continue
            fd = _open_file(dfd, entry, folder / entry)
            try:
                if gid is not None:
                    os.fchown(fd, 0, gid)
                os.fchmod(fd, 0o664)
            finally:
                os.close(fd)
        if gid is not None:
            os.fchown(dfd, 0, gid)
        os.fchmod(dfd, 0o2775)
    return folder


def install_unit(root: Path, exo_command: Path, say: Say, report: Report | None = None) -> Path:
    text = shipped_unit().replace(UNIT_EXEC, str(exo_command))
    dst = root / UNIT_DIR / UNIT_NAME
    with open_dir(root, UNIT_DIR, create=True) as dfd:
        write_under(dfd, UNIT_NAME, text.encode(), 0o644, None)
    say(f"{dst}: installed (ExecStart={exo_command} daemon run)")
    if report is not None:
        report.installed.append(str(dst))
    return dst


def install(root: Path, sources: dict[str, Path], force: bool, say: Say, report: Report, exo_command: Path | None = None) -> None:
    """The install's steps, once :func:`preflight` found nothing in the way (each checked again as it goes)."""
    ensure_user(root, say, report)
    install_config(root, sources, force, say, report)
    install_unit(root, exo_command or Path(sys.executable).with_name("exo"), say, report)


def summary(report: Report) -> str:
    """The closing line: what this run installed, created and kept."""
    done = [*report.accounts]
    if report.installed:
        done.append(f"{len(report.installed)} files ({', '.join(Path(p).name for p in report.installed)})")
    text = "installed: " + (", ".join(done) if done else "nothing new")
    if report.kept:
        text += f"; kept as they were: {', '.join(report.kept)}"
    return text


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
    report = Report()
    try:
        sources = config_sources(args.config_from)
        preflight(root, sources)
    except InstallRefused as err:
        print(f"error: {err}; nothing was installed", file=sys.stderr)
        return 2
    try:
        install(root, sources, args.force_config, say, report)
    except InstallRefused as err:
        print(f"error: {err}", file=sys.stderr)
        print(summary(report) + " before that", file=sys.stderr)
        return 2
    except subprocess.CalledProcessError as err:
        print(f"error: {' '.join(err.cmd)} failed: {err.stderr.strip()}", file=sys.stderr)
        return 1
    except OSError as err:
        print(f"error: {err}", file=sys.stderr)
        print(summary(report) + " before that", file=sys.stderr)
        return 1
    if root == Path("/") and not args.no_reload:
        subprocess.run(["systemctl", "daemon-reload"], check=False)
        say("systemctl daemon-reload: done")
    folder = root / CONFIG_DIR
    say(summary(report))
    say(
        f"next: edit {folder / 'exo.yaml'} for the hardware (motors.backend: can, can.interface: socketcan, can.channel: can0, motor ids),"
        f" run `exo check-config --config {folder}`, then `systemctl enable --now exo-daemon`"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``exo install`` runs as root (issue 28): it writes nothing outside its root, whatever links, files
and folders the root holds; it refuses in one line, having changed nothing, when a symbolic link,
a bad ``etc/group`` or a missing ``--config-from`` is in the way; and it says what it installed."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path, PurePosixPath

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from exo_daemon import install as inst

EXO = str(Path(sys.executable).with_name("exo"))
pytestmark = pytest.mark.skipif(os.geteuid() != 0, reason="installing writes as root and creates a system user: root only")


def snapshot(folder: Path) -> dict[str, tuple]:
    """Every entry under ``folder``: kind, mode, owner, size, content (not following links)."""
    out: dict[str, tuple] = {}
    for dirpath, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = Path(dirpath) / name
            st_ = os.lstat(p)
            body = p.read_bytes() if stat.S_ISREG(st_.st_mode) else os.readlink(p) if stat.S_ISLNK(st_.st_mode) else None
            out[str(p.relative_to(folder))] = (st_.st_mode, st_.st_uid, st_.st_gid, st_.st_nlink, body)
    return out


def system_root(path: Path, accounts: bool = False) -> Path:
    (path / "etc").mkdir(parents=True)
    for name in ("passwd", "group", "shadow", "gshadow"):
        (path / "etc" / name).write_text("")
    if accounts:
        (path / "etc" / "group").write_text("exo:x:990:\n")
        (path / "etc" / "passwd").write_text("exo:x:990:990::/nonexistent:/usr/sbin/nologin\n")
    return path


def exo_install(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([EXO, "install", *args], capture_output=True, text=True, timeout=60)


@pytest.fixture
def outside(tmp_path):
    """A secret file, owner-only, beside the root: what an install must never touch."""
    out = tmp_path / "outside"
    out.mkdir()
    secret = out / "secret"
    secret.write_text("do not touch\n")
    secret.chmod(0o600)
    return out


@pytest.mark.parametrize("force", [False, True], ids=["kept", "force-config"])
def test_a_symlink_in_the_config_folder_is_refused_and_what_it_points_at_untouched(tmp_path, outside, force):
    root = system_root(tmp_path / "root")
    (root / "etc" / "exo-pbbo").mkdir()
    (root / "etc" / "exo-pbbo" / "exo.yaml").symlink_to(outside / "secret")
    before, root_before = snapshot(outside), snapshot(root)
    res = exo_install("--root", str(root), *(["--force-config"] if force else []))
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    assert "exo.yaml is a symbolic link: refusing to install through it" in res.stderr and "nothing was installed" in res.stderr
    assert snapshot(outside) == before and snapshot(root) == root_before  # mode 0600, root's group, content: as they were


@pytest.mark.parametrize("link", ["etc/exo-pbbo", "etc/systemd", "etc/systemd/system", "etc/group", "etc/exo-pbbo/profiles.yaml.last-good"])
def test_a_symlink_anywhere_on_the_way_is_refused(tmp_path, outside, link):
    root = system_root(tmp_path / "root")
    target = root / link
    target.parent.mkdir(parents=True, exist_ok=True)
    target.unlink(missing_ok=True)
    target.symlink_to(outside if link.count("/") == 1 and not link.endswith("group") else outside / "secret")
    before, root_before = snapshot(outside), snapshot(root)
    res = exo_install("--root", str(root))
    assert res.returncode == 2 and f"{root / link} is a symbolic link" in res.stderr, res.stderr
    assert snapshot(outside) == before and snapshot(root) == root_before


def test_a_hard_link_into_the_config_folder_is_refused(tmp_path, outside):
    root = system_root(tmp_path / "root")
    (root / "etc" / "exo-pbbo").mkdir()
    os.link(outside / "secret", root / "etc" / "exo-pbbo" / "profiles.yaml")
    before = snapshot(outside)
    res = exo_install("--root", str(root))
    assert res.returncode == 2 and "other hard link" in res.stderr, res.stderr
    assert snapshot(outside) == before


def test_a_missing_config_folder_to_install_from_is_an_error_before_anything_is_done(tmp_path):
    root = system_root(tmp_path / "root")
    before = snapshot(root)
    cases = ((tmp_path / "nope", "no such folder"), (root / "etc" / "passwd", "not a folder"),
             (tmp_path / "empty", "the folder holds no config file"))
    for source, words in cases:
        if source.name == "empty":
            source.mkdir()
        res = exo_install("--root", str(root), "--config-from", str(source))
        assert res.returncode == 2 and f"--config-from {source}: {words}" in res.stderr, res.stderr
        assert "nothing was installed" in res.stderr
        assert snapshot(root) == before  # no user, no group, no folder made


@pytest.mark.parametrize("line", ["exo:x:abc:", "exo:x::", "exo", "exo:x:-5:", "exo:x:99999999999:"])
def test_a_bad_group_file_is_one_line_naming_it(tmp_path, line):
    root = system_root(tmp_path / "root")
    (root / "etc" / "group").write_text(f"root:x:0:\n{line}\n")
    (root / "etc" / "passwd").write_text("exo:x:990:990::/nonexistent:/usr/sbin/nologin\n")
    before = snapshot(root)
    res = exo_install("--root", str(root))
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    assert f"{root / 'etc' / 'group'} line 2: group exo has gid" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert snapshot(root) == before


def test_an_install_says_what_it_installed_and_what_it_kept(tmp_path):
    root = system_root(tmp_path / "root")
    res = exo_install("--root", str(root))
    assert res.returncode == 0, res.stderr
    assert "installed: group exo, user exo, " in res.stdout and "exo.yaml" in res.stdout and "exo-daemon.service" in res.stdout
    folder = root / "etc" / "exo-pbbo"
    gid = inst.exo_gid((root / "etc" / "group").read_text(), root / "etc" / "group")
    assert folder.stat().st_gid == gid and stat.S_IMODE(folder.stat().st_mode) == 0o2775
    assert all(p.stat().st_gid == gid and stat.S_IMODE(p.stat().st_mode) == 0o664 for p in folder.iterdir())
    again = exo_install("--root", str(root))
    assert again.returncode == 0 and "installed: 1 files (exo-daemon.service); kept as they were: " in again.stdout, again.stdout
    assert "exo.yaml" in again.stdout.split("kept as they were: ")[1], again.stdout


# --- random roots: never a write outside ------------------------------------------------------
NAMES = ["etc", "exo-pbbo", "systemd", "system", "exo.yaml", "profiles.yaml", "exo-daemon.service", "group", "passwd", "x"]
KINDS = ["dir", "file", "link-out-file", "link-out-dir", "link-abs", "link-dangling", "link-loop", "link-in", "hardlink-out"]
KIND = st.sampled_from(KINDS)


@st.composite
def trees(draw):
    """Entries to make under the root: (relative path, kind), parents first; etc/passwd and etc/group hold exo."""
    out = []
    for _ in range(draw(st.integers(1, 8))):
        depth = draw(st.integers(1, 4))
        parts = [draw(st.sampled_from(NAMES)) for _ in range(depth)]
        if draw(st.booleans()):  # most often where the install goes
            parts = [*draw(st.sampled_from([["etc", "exo-pbbo"], ["etc", "systemd", "system"], ["etc"]])), parts[-1]]
        out.append(("/".join(parts), draw(KIND)))
    return out


def make_tree(root: Path, outside: Path, entries: list[tuple[str, str]]) -> None:
    for rel, kind in entries:
        p = root / rel
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            if os.path.lexists(p):
                continue
            if kind == "dir":
                p.mkdir()
            elif kind == "file":
                p.write_text("mine\n")
            elif kind == "link-out-file":
                p.symlink_to(os.path.relpath(outside / "secret", p.parent))
            elif kind == "link-out-dir":
                p.symlink_to(outside)
            elif kind == "link-abs":
                p.symlink_to("/etc")
            elif kind == "link-dangling":
                p.symlink_to(outside / "not-yet")
            elif kind == "link-loop":
                p.symlink_to(p.name)
            elif kind == "link-in":
                p.symlink_to(root / "etc")
            elif kind == "hardlink-out":
                os.link(outside / "secret", p)
        except OSError:  # a parent is a file or a link: this entry cannot be made there
            continue


def _ident(path: str) -> tuple[int, ...]:
    s = os.lstat(path)
    return (s.st_ino, s.st_mode, s.st_uid, s.st_gid, s.st_size, s.st_mtime_ns)


FUZZ = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@FUZZ
@given(entries=trees(), force=st.booleans())
def test_random_roots_never_get_a_write_outside(tmp_path_factory, entries, force):
    base = tmp_path_factory.mktemp("roots")
    outside = base / "outside"
    outside.mkdir()
    (outside / "secret").write_text("do not touch\n")
    (outside / "secret").chmod(0o600)
    (outside / "dir").mkdir()
    root = system_root(base / "root", accounts=True)
    make_tree(root, outside, entries)
    before = snapshot(outside)
    host_etc = {p: _ident(p) for p in ("/etc/passwd", "/etc/group")}
    said: list[str] = []
    sources = inst.config_sources(None)
    try:
        inst.preflight(root, sources)
        inst.install(root, sources, force, said.append, inst.Report(), Path("/opt/exo/bin/exo"))
    except inst.InstallRefused as err:
        assert "\n" not in str(err)
    else:  # it went through: everything it wrote is in place, as files of their own
        for name in sources:
            p = root / "etc" / "exo-pbbo" / name
            assert stat.S_ISREG(os.lstat(p).st_mode) and os.lstat(p).st_nlink == 1
        assert stat.S_ISREG(os.lstat(root / inst.UNIT_DIR / inst.UNIT_NAME).st_mode)
    assert snapshot(outside) == before
    assert {p: _ident(p) for p in host_etc} == host_etc
    assert not any(".tmp" in name for _, _, files in os.walk(root) for name in files), "a temporary file was left behind"


def test_check_tree_names_the_first_link(tmp_path):
    (tmp_path / "etc").mkdir()
    (tmp_path / "etc" / "exo-pbbo").symlink_to("/tmp")
    with pytest.raises(inst.InstallRefused, match=r"etc/exo-pbbo is a symbolic link"):
        inst.check_tree(tmp_path, PurePosixPath("etc/exo-pbbo/exo.yaml"), "file")

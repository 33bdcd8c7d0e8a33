"""``exo daemon sim --walk-file``: the walk's record written where it is asked (through a
symlink), nothing half-written left on a full disk, and :func:`load_walk` refusing what is
not a walk record with a ``ValueError`` naming the file."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from exo_daemon.simulation.walk_record import COLUMNS, load_walk
from tests.helpers import EXO, SmallDisk


def sim(walk_file: Path, seconds: str = "1", **kw: object) -> subprocess.CompletedProcess:
    return subprocess.run([EXO, "daemon", "sim", "--duration", seconds, "--walk-file", str(walk_file)],
                          capture_output=True, text=True, timeout=120, **kw)  # type: ignore[call-overload]  # fmt: skip


def test_a_walk_file_through_a_symlink_is_written_at_its_target_and_the_link_is_kept(tmp_path):
    (tmp_path / "records").mkdir()
    target = tmp_path / "records" / "walk.npz"
    link = tmp_path / "walk.npz"
    link.symlink_to(target)
    res = sim(link)
    assert res.returncode == 0, res.stderr
    assert link.is_symlink() and target.is_file(), (link.is_symlink(), sorted(p.name for p in tmp_path.rglob("*")))
    assert len(load_walk(link)["t"]) > 50  # 1 s at 100 samples/s


def test_a_walk_file_on_a_full_disk_is_a_clear_error_and_leaves_no_part_file(tmp_path):
    with SmallDisk(tmp_path / "disk", 8192) as disk:
        res = sim(disk.dir / "walk.npz", "3", preexec_fn=disk.preexec)
        left = sorted(p.name for p in disk.dir.iterdir())
    assert res.returncode == 2, (disk.kind, res.stdout, res.stderr)
    assert "Traceback" not in res.stderr and res.stderr.strip().splitlines()[-1].startswith("error: --walk-file "), res.stderr
    assert left == [], (disk.kind, left)


def test_load_walk_refuses_what_is_not_a_walk_record_naming_the_file(tmp_path):
    cols = {c: np.arange(5.0) for c in COLUMNS}
    np.savez(tmp_path / "good.npz", **cols)
    assert set(load_walk(tmp_path / "good.npz")) == set(COLUMNS)
    (tmp_path / "cut.npz").write_bytes((tmp_path / "good.npz").read_bytes()[:300])
    (tmp_path / "text.npz").write_text("not numpy\n")
    np.save(tmp_path / "one.npy", np.arange(3.0))
    (tmp_path / "one.npy").rename(tmp_path / "one.npz")
    np.savez(tmp_path / "objects.npz", **(cols | {"t": np.array([{"a": 1}], dtype=object)}))
    np.savez(tmp_path / "words.npz", **(cols | {"t": np.array(["a", "b"])}))
    np.savez(tmp_path / "ragged.npz", **(cols | {"t": np.arange(3.0)}))
    np.savez(tmp_path / "foreign.npz", x=np.arange(3.0))
    for name in ("cut", "text", "one", "objects", "words", "ragged", "foreign"):
        with pytest.raises(ValueError, match=f"{name}.npz: not a walk record"):
            load_walk(tmp_path / f"{name}.npz")

"""``exo daemon sim --walk-file``: the walk's record written where it is asked (through a
symlink), nothing half-written left on a full disk, and :func:`load_walk` refusing what is
not a walk record with a ``ValueError`` naming the file."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from exo_daemon.control.observers import LegSample, TickSample
from exo_daemon.simulation.walk_record import COLUMNS, WalkRecorder, load_walk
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


class _Walker:
    """What the recorder reads of a walker: a wearer walking on and on."""

    speed, activity, stride_kind, slope, strides, distance, finished_at = 1.0, "walk", "normal", 0.0, 0, 0.0, None


def _tick(t: float) -> TickSample:
    leg = LegSample(q=0.1, qd=0.2, tau_d=1.0, tau_hat=0.9, u=1.1, current=1.0, temperature=30.0)
    return TickSample(t=t, state="assist", phase=10.0, cycle_time=1.1, speed=1.0, legs={"left": leg, "right": leg}, walking="walking")


def test_a_walk_with_no_end_is_kept_whole_in_bounded_memory_at_a_coarser_step():
    rec = WalkRecorder(_Walker(), every=10, max_rows=100)  # type: ignore[arg-type]  # a stand-in walker
    for i in range(1, 100_001):  # 100 s of 1 kHz ticks: 10,000 rows at every=10
        rec.offer(_tick(i / 1000))
    t = rec.arrays()["t"]
    assert len(t) < 100 and all(len(v) == len(t) for v in rec.arrays().values())
    steps = np.diff(t)
    assert np.allclose(steps, steps[0]) and steps[0] == pytest.approx(rec.every / 1000)  # one even step throughout
    assert t[0] <= 1.5 * steps[0] and t[-1] >= 100.0 - steps[0]  # the whole walk: its start and its end within a step
    unbounded = WalkRecorder(_Walker(), every=10)  # type: ignore[arg-type]
    for i in range(1, 20_001):
        unbounded.offer(_tick(i / 1000))
    assert len(unbounded.arrays()["t"]) == 2000  # the benchmark's recorder keeps every row
    with pytest.raises(ValueError, match="max_rows"):
        WalkRecorder(_Walker(), max_rows=1)  # type: ignore[arg-type]

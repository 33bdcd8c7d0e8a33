"""The laptop's share of the machine: a cpuset holds a child's threads even where they set their own affinity."""

import ast
import os
import subprocess
import sys

import pytest

from exo_bench import cpu_interrupts
from exo_bench.cpu_confine import CpuConfinement

WIDEN = "import os; os.sched_setaffinity(0, range(os.cpu_count())); print(sorted(os.sched_getaffinity(0)))"


ALLOWED = sorted(os.sched_getaffinity(0))


@pytest.mark.skipif(len(ALLOWED) < 2, reason="needs a second core to confine to")
def test_a_confined_child_cannot_widen_its_own_affinity():
    target = ALLOWED[-1]
    with CpuConfinement({target}) as confine:
        res = subprocess.run([sys.executable, "-c", WIDEN], capture_output=True, text=True, preexec_fn=confine.join, timeout=30)
        assert res.returncode == 0, res.stderr
        if not confine.confined:
            assert "affinity only" in confine.how and "no cpuset cgroup" in confine.how
            assert len(ast.literal_eval(res.stdout.strip())) > 1  # plain affinity: the child left, as Chromium's threads do
            pytest.skip(f"no cpuset cgroup on this machine: {confine.how}")
        assert res.stdout.strip() == f"[{target}]", confine.how  # asked for every core, held to one
        group = confine.path.parent
        stray = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"], preexec_fn=confine.join)
        assert stray.pid in confine.members()
    assert not group.exists()  # removed with the confinement,
    assert stray.wait(timeout=10) == -9  # and a member left behind is killed rather than let loose on every core


def test_without_a_cgroup_file_system_it_says_so(tmp_path):
    with CpuConfinement({0}, v1_root=tmp_path / "v1", v2_root=tmp_path / "v2") as confine:
        assert not confine.confined and "affinity only (CPU 0" in confine.how and "no cgroup v1 cpuset" in confine.how
        kept = os.sched_getaffinity(0)
        try:
            confine.join()  # still places the caller by affinity
            assert os.sched_getaffinity(0) == {0}
        finally:
            os.sched_setaffinity(0, kept)
    with pytest.raises(ValueError, match="at least one CPU"):
        CpuConfinement(set())


def test_a_v1_cpuset_is_made_with_the_cpus_and_the_parents_memory_nodes(tmp_path):
    (tmp_path / "cpuset.cpus").write_text("0-3\n")
    (tmp_path / "cpuset.mems").write_text("0\n")
    with CpuConfinement({2, 3}, name="t", v1_root=tmp_path, v2_root=tmp_path / "none") as confine:
        assert confine.confined and confine.path == tmp_path / "t" / "cgroup.procs"
        assert (tmp_path / "t" / "cpuset.cpus").read_text() == "2,3" and (tmp_path / "t" / "cpuset.mems").read_text() == "0"


def test_cpu_counters_of_one_core():
    before = cpu_interrupts.snapshot(0)
    if not before:
        pytest.skip("no /proc counters on this system")
    assert any(k.startswith("irq LOC") for k in before) and any(k.startswith("softirq TIMER") for k in before)
    sum(range(2_000_000))
    after = cpu_interrupts.snapshot(0)
    diff = cpu_interrupts.difference(after, before)
    assert all(v >= 0 for v in diff.values())
    ms = cpu_interrupts.stat_ms_per_s({"stat irq (ticks)": 5, "irq LOC Local timer interrupts": 100}, 2.0)
    assert ms == {"irq": pytest.approx(2.5 * 1000.0 / os.sysconf("SC_CLK_TCK"))}
    changed = cpu_interrupts.most_changed({"a": {"irq X": 10, "irq Y": 300}, "b": {"irq X": 10, "irq Y": 30}}, {"a": 1.0, "b": 1.0})
    assert changed[0] == ("irq Y", {"a": 300.0, "b": 30.0}) and changed[1][0] == "irq X"


def test_a_v2_cpuset_switches_the_controller_on_and_off_again(tmp_path):
    (tmp_path / "cgroup.controllers").write_text("cpu cpuset memory\n")
    (tmp_path / "cgroup.subtree_control").write_text("memory\n")
    with CpuConfinement({1}, name="t", v1_root=tmp_path / "no-v1", v2_root=tmp_path) as confine:
        assert confine.confined and (tmp_path / "t" / "cpuset.cpus").read_text() == "1"
        assert (tmp_path / "cgroup.subtree_control").read_text() == "+cpuset"
    assert (tmp_path / "cgroup.subtree_control").read_text() == "-cpuset"

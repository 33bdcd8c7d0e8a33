"""Hypervisor steal from /proc/stat: parsing, per-CPU laps, and a machine without it."""

import math

import pytest

from exo_bench.host_steal import PROC_STAT, StealMeter, parse_steal_ticks

STAT = """cpu  2034219 15950 140815 3710425 5744 0 9151 10848 0 0
cpu0 850945 3448 52443 2027999 709 0 4328 5336 0 0
cpu1 1183274 12501 88372 1682426 5035 0 4823 5511 0 0
intr 123 0 0
ctxt 999
"""


def test_steal_is_the_eighth_number_of_each_cpu_line():
    assert parse_steal_ticks(STAT) == {0: 5336, 1: 5511}


def test_an_old_kernel_without_the_column_counts_no_steal():
    assert parse_steal_ticks("cpu0 1 2 3 4 5 6 7\n") == {0: 0}


def test_a_garbled_cpu_line_names_itself():
    with pytest.raises(ValueError, match="cpu1"):
        parse_steal_ticks("cpu1 1 2 3 4 5 6 7 x\n")


def test_laps_count_only_the_meters_cpus(tmp_path):
    f = tmp_path / "stat"
    f.write_text(STAT)
    one, both = StealMeter([1], stat_path=f), StealMeter(None, stat_path=f)
    f.write_text(STAT.replace(" 5336 ", " 5338 ").replace(" 5511 ", " 5516 "))
    assert one.lap() == pytest.approx(5 * one.tick_s)
    assert both.lap() == pytest.approx(7 * both.tick_s)
    assert one.lap() == 0.0  # nothing since the last lap


def test_unreadable_stat_gives_nan_not_an_error(tmp_path):
    m = StealMeter([0], stat_path=tmp_path / "missing")
    assert not m.available
    assert math.isnan(m.lap())


@pytest.mark.skipif(not PROC_STAT.exists(), reason="no /proc/stat (not Linux)")
def test_this_machine_reads():
    m = StealMeter()
    assert m.available
    assert m.lap() >= 0.0

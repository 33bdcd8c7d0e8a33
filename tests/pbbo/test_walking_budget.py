"""The walking budget goes on from the wearer's walking that day, until they have rested."""

import time

import pytest

from exo_pbbo.session.walking_clock import WalkingClock, walked_before
from exo_protocol.units import duration_words


def test_walking_carries_over_until_a_rest_or_another_day():
    now = time.mktime((2026, 12, 23, 12, 0, 0, 0, 0, -1))
    assert walked_before(600.0, now - 60, now, break_s=300) == 600.0  # a minute's gap is no rest
    assert walked_before(600.0, now - 300, now, break_s=300) == 0.0  # a gap of break_s is one
    assert walked_before(600.0, None, now, break_s=300) == 0.0  # never walked
    midnight = time.mktime((2026, 12, 24, 0, 0, 30, 0, 0, -1))
    assert walked_before(600.0, midnight - 60, midnight, break_s=300) == 0.0  # yesterday's walking
    assert walked_before(-5.0, now - 1, now, break_s=300) == 0.0


def test_the_clock_hands_its_figure_to_the_store_and_a_break_zeroes_it():
    saved: list[float] = []
    clock = WalkingClock(100.0)
    clock.on_save = saved.append
    clock.poll(0.0)
    clock.poll(0.5)
    clock.poll(5.0)  # a hung poll counts at most MAX_STEP_S
    clock.save()
    clock.reset()
    assert saved == [pytest.approx(101.5), 0.0]


@pytest.mark.parametrize(("s", "words"), [(45, "45 s"), (150, "2 min 30 s"), (900, "15 min"), (0.2, "0 s"), (float("nan"), "0 s")])
def test_durations_read_as_a_clinician_says_them(s, words):
    assert duration_words(s) == words

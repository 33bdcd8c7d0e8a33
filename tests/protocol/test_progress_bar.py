"""Progress lines: what is done of what, and the time left at the pace so far."""

import io

from exo_protocol.progress_bar import ProgressBar, bar_line


def test_the_line_says_what_is_done_and_the_time_left_at_the_pace_so_far():
    assert bar_line(0, 25, "votes", 0.0, width=10) == "[----------] 0/25 votes, time left unknown"
    assert bar_line(5, 25, "votes", 60.0, width=10) == "[##--------] 5/25 votes, 4 min left"
    assert bar_line(25, 25, "votes", 300.0, width=10, note="done") == "[##########] 25/25 votes, done · done"
    assert bar_line(412.7, 800, "m", 30.0, width=4) == "[##--] 413/800 m, 28 s left"


def test_to_a_file_it_writes_a_line_per_tenth_of_the_task():
    out = io.StringIO()
    bar = ProgressBar(100, "m", label="[outdoor]", stream=out)
    for walked in range(0, 101, 2):
        bar.update(walked)
    bar.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 11 and lines[0].startswith("[outdoor] [") and "100/100 m, done" in lines[-1]

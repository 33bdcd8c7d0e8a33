"""What the laptop's commands print reads right: names in any script line up."""

import subprocess

import pytest

from exo_protocol import columns
from tests.helpers import EXO


def exo(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([EXO, *args], capture_output=True, text=True, timeout=60, cwd=cwd)


def test_terminal_width_counts_wide_and_combining_characters():
    assert columns.width("kim") == 3 and columns.width("김민준") == 6 and columns.width("e\u0301") == 1
    assert columns.ljust("김민준", 8) == "김민준  " and columns.ljust("toolong", 3) == "toolong"


@pytest.mark.slow
def test_wearer_and_session_lists_line_up_names_in_any_script(tmp_path):
    store = str(tmp_path / "s.db")
    for name in ("김민준", "kim", "a-very-long-wearer-name-of-thirty-chars"):
        assert exo("wearer", "--store", store, "add", name, "--mass", "60").returncode == 0
    lines = exo("wearer", "--store", store, "list").stdout.splitlines()
    header_end = columns.width(lines[0][: lines[0].index("mass kg") + len("mass kg")])
    assert {columns.width(ln[: ln.index("60.0") + len("60.0")]) for ln in lines[1:]} == {header_end}, lines
    listing = exo("session", "--store", store, "list")
    assert listing.returncode == 0 and listing.stdout.splitlines()[0].split() == ["id", "wearer", "speed", "status", "votes", "VA"]
    none = exo("session", "--store", store, "export", "1", cwd=tmp_path)
    assert none.returncode == 2 and "no session 1" in none.stderr


def test_two_sessions_of_one_wearer_and_speed_are_told_apart_in_the_per_speed_figure():
    from exo_pbbo.session.report import profile_label

    first = {"wearer": "kim", "speed_mps": 0.6, "id": 2, "va": 0.8, "accepted": False}
    second = first | {"id": 3, "va": 1.0, "accepted": True}
    assert profile_label(first) == "kim 0.6 m/s (session 2, VA 0.80)"
    assert profile_label(second) == "kim 0.6 m/s (session 3, VA 1.00, accepted)"

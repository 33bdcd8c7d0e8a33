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

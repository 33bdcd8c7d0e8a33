"""Text files read one bounded line at a time: the study's CSV exports and the heart-rate
strap's recorded payloads end in one error naming the line, whatever the file holds."""

import io

import pytest

from exo_pbbo.study.heart_rate import read_payloads
from exo_pbbo.study.tables import InputError, read_csv_columns
from exo_pbbo.study.text_lines import LineProblem, bounded_lines

BAD = [
    (b"0.0 0648\n" + b"1.0 " + b"0" * 5000 + b"\n", 2, "too long"),
    (b"0.0 0648\n1.0 06\x0048\n", 2, "nul"),
    (b"0.0 0648\n1.0 0648\n\xff\xfe 0648\n", 3, "not text"),
]


@pytest.mark.parametrize(("data", "n", "kind"), BAD)
def test_bounded_lines_name_the_first_line_that_is_not_one(data, n, kind):
    f = io.TextIOWrapper(io.BytesIO(data), encoding="utf-8", errors="surrogateescape")  # as open_text opens a file
    got = []
    with pytest.raises(LineProblem) as err:
        for i, line in bounded_lines(f, 1024):
            got.append((i, line))
    assert (err.value.n, err.value.kind) == (n, kind)
    assert [i for i, _ in got] == list(range(1, n))  # every good line before it, numbered from 1


def test_bounded_lines_read_no_more_than_the_bound_of_a_huge_line():
    class Counting(io.StringIO):
        asked = 0

        def readline(self, size=-1):  # noqa: ANN001, ANN202
            Counting.asked = max(Counting.asked, size)
            return super().readline(size)

    with pytest.raises(LineProblem, match="too long"):
        list(bounded_lines(Counting("x" * 1_000_000), 100))
    assert Counting.asked == 101


@pytest.mark.parametrize(("data", "n", "kind"), BAD)
def test_recorded_payloads_name_the_bad_line(tmp_path, data, n, kind):
    path = tmp_path / "hr.txt"
    path.write_bytes(data)
    with pytest.raises(ValueError, match=rf"hr.txt:{n}: (not text|not a line of recorded payloads)") as err:
        read_payloads(path)
    assert ("not text" in str(err.value)) == (kind == "not text")


@pytest.mark.parametrize(
    ("data", "why"),
    [
        (b"t,VO2\n0,300\n1,3\x0000\n", "line 3 holds NUL bytes: not a text CSV file"),
        (b"t,VO2\n0,300\n\xff1,300\n", "not a text (UTF-8) CSV file (line 3)"),
        (b"t,VO2\n" + b"1" * 70_000 + b"\n", "line 2 is longer than 65536 characters"),
    ],
)
def test_a_csv_export_names_the_bad_line(tmp_path, data, why):
    path = tmp_path / "k5.csv"
    path.write_bytes(data)
    with pytest.raises(InputError, match="metabolic file .*k5.csv: ") as err:
        read_csv_columns(path, {"t": "t", "vo2": "VO2"}, "metabolic", "")
    assert why in str(err.value)

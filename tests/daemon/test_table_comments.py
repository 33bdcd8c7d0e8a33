"""A person's comments in profiles.yaml stay where they stood across the daemon's saves."""

from hypothesis import given, settings
from hypothesis import strategies as st

from exo_daemon.control.profile_limits import ProfileLimits
from exo_daemon.control.profile_table import ProfileTable
from exo_daemon.control.table_comments import comments_of, with_comments
from exo_daemon.control.table_file import ProfileTables
from exo_daemon.settings import load_exo_config
from exo_protocol.profile import Profile, TableRow

CFG = load_exo_config()
ROW = Profile(15.0, 5.0, 37.0, 1.5, 65.0, -9.5)


def _tables(names: list[str], speeds: list[float]) -> ProfileTables:
    limits = ProfileLimits(CFG.safe_bounds, CFG.actuator.peak_torque)
    rows = [TableRow(speed_mps=v, params=ROW) for v in speeds]
    tables = ProfileTables(ProfileTable(rows, limits), {})
    for n in names:
        tables = tables.with_table(n, ProfileTable(rows, limits))
    return tables


NAMES = st.lists(st.sampled_from(["kim", "Zoé", "김민준", "O'Neil #2", "ana: left", "- bob"]), unique=True, max_size=4)
SPEEDS = st.lists(st.sampled_from([0.4, 0.6, 1.0, 1.25, 1.4, 2.0]), unique=True, min_size=1, max_size=4)
NOTES = st.text(st.characters(blacklist_categories=("Cc", "Cs", "Zl", "Zp")), max_size=30).map(lambda t: ("# " + t.strip()).rstrip())


@settings(max_examples=60, deadline=None)
@given(NAMES, SPEEDS, st.data())
def test_every_comment_goes_back_where_it_stood(names, speeds, data):
    clean = _tables(names, speeds).text()
    lines = clean.splitlines()
    noted: list[str] = []
    for i, line in enumerate(lines):
        if i <= 1 or line.startswith("#"):
            noted.append(line)  # comments before the first key are the leading block's (kept as the header)
            continue
        indent = line[: len(line) - len(line.lstrip())]
        noted += [indent + n for n in data.draw(st.lists(NOTES, max_size=2))]
        end = data.draw(st.one_of(st.just(""), NOTES))
        noted.append(f"{line}  {end}" if end else line)
    text = "\n".join(noted) + "\n"
    assert with_comments(clean, comments_of(text)) == text


def test_a_comment_goes_with_its_row_when_the_row_is_deleted():
    text = _tables(["kim"], [0.6, 1.0]).text()
    with_notes = text.replace("  - speed_mps: 0.6\n", "  # kim at 0.6: too strong\n  - speed_mps: 0.6\n")
    kept = with_comments(_tables(["kim"], [1.0]).text(), comments_of(with_notes))
    assert "too strong" not in kept
    assert "too strong" in with_comments(_tables(["kim"], [0.6]).text(), comments_of(with_notes))

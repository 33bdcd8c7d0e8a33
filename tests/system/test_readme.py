"""The README stays true to the code: its wire table lists every key, its command table names
installed commands, and its two set-up commands are the ones CI runs."""

from __future__ import annotations

import re
from pathlib import Path

from exo_protocol import wire
from exo_protocol.cli import registered

README = (Path(__file__).resolve().parents[2] / "README.md").read_text()


def test_the_wire_table_lists_every_key_and_no_other():
    section = README[README.index("## Wire protocol") :]
    section = section[: section.index("\n## ", 1)]
    listed = set(re.findall(r"^\| `([a-z_/]+)` \|", section, re.M))
    every = {getattr(wire.keys("X"), f).removeprefix("exo/X/") for f in wire.KeyExprs.__dataclass_fields__}
    assert listed == every, f"missing {sorted(every - listed)}, not keys {sorted(listed - every)}"


def test_every_command_the_readme_names_is_installed():
    named = set(re.findall(r"`exo ([a-z-]+)", README))
    assert named <= set(registered()), sorted(named - set(registered()))


def test_the_test_command_follows_its_marker_and_installs_the_workspace():
    after = README[README.index("<!-- test-command -->") :].splitlines()
    command = next(line.strip() for line in after[1:] if line.strip())
    assert "pip install -e '.[dev]'" in command and command.endswith("-m pytest -q -n 2 --dist loadgroup")

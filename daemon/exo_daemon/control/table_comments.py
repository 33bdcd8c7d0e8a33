"""The comments a person wrote in ``profiles.yaml``, carried over when the daemon saves it.

The daemon writes the file from its tables (:meth:`ProfileTables.text`), so whatever the
file said besides its data would be lost on the first save. The comments are kept by where
they stand: a block of comment lines is tied to the line after it (a top-level key, a
wearer, or a row by its speed), and a comment at the end of a row's line stays with that
row. :func:`comments_of` reads them from the old text; :func:`with_comments` puts each one
back before (or after) the same place in the new text. A comment whose place is gone (a row
or wearer deleted) goes with it. The file's leading block is the header's
(:func:`exo_daemon.control.table_file.leading_comments`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import yaml

from exo_protocol import wire

#: where a comment stands: ("key", name) a top-level key, ("wearer", key) a wearer's table,
#: ("row", section, speed) a row ("" section: the default table), ("params", section, speed)
#: the row's params line (for the comment at its end)
Place = tuple[str, ...]

_ROW = re.compile(r"^\s*-\s*\{?\s*speed_mps:\s*([-+0-9.eE]+)")
_PARAMS = re.compile(r"^\s*params:\s*\[[-+0-9.eE,\s]*\]")


@dataclass
class Comments:
    """Comment blocks by the place they stand before, and end-of-line comments by place."""

    before: dict[Place, list[str]] = field(default_factory=dict)
    after: dict[Place, str] = field(default_factory=dict)


def _key_name(text: str, opens: bool = False) -> str | None:
    """The mapping key a line such as ``  'O''Neil':`` names, or None; with ``opens``, only a
    key whose value follows on the next lines."""
    try:
        data = yaml.safe_load(text.strip())
    except yaml.YAMLError:
        return None
    if isinstance(data, dict) and len(data) == 1:
        ((key, value),) = data.items()
        return None if opens and value is not None else str(key)
    return None


def _end_comment(line: str) -> str:
    """The comment at the end of ``line`` ("" if none): the first " #" after which the line
    still reads as the same YAML without it (a '#' inside a quoted name is not one)."""
    for m in re.finditer(r"\s#", line):
        try:
            if yaml.safe_load(line[: m.start()].strip()) == yaml.safe_load(line.strip()):
                return line[m.start() :].strip()
        except yaml.YAMLError:
            continue
    return ""


def _places(lines: list[str]) -> list[Place | None]:
    """The place each line of a ``profiles.yaml`` text stands for (None: no place)."""
    out: list[Place | None] = []
    top, section, speed = "", "", ""
    for line in lines:
        place: Place | None = None
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            out.append(None)
            continue
        indent = len(line) - len(line.lstrip())
        row = _ROW.match(line)
        if row:
            speed = f"{float(row.group(1)):g}"
            place = ("row", section, speed)
        elif _PARAMS.match(line) and speed:
            place = ("params", section, speed)
        elif indent == 0 and (name := _key_name(line)) is not None:
            top, section, speed = name, "", ""
            place = ("key", name)
        elif top == "wearers" and (name := _key_name(line, opens=True)) is not None:
            section, speed = wire.wearer_key(name), ""
            place = ("wearer", section)
        out.append(place)
    return out


def comments_of(text: str) -> Comments:
    """The comments of ``text`` past its leading block, by place."""
    lines = text.splitlines()
    places = _places(lines)
    found = Comments()
    block: list[str] = []
    started = False  # the leading block is the header's
    for line, place in zip(lines, places):
        stripped = line.strip()
        if stripped.startswith("#"):
            if started:
                block.append(stripped)
            continue
        if not stripped:
            continue
        started = True
        if place is not None and block:
            found.before[place] = block
        block = []
        if place is not None and (note := _end_comment(line)):
            found.after[place] = note
    return found


def with_comments(text: str, comments: Comments) -> str:
    """``text`` with ``comments`` put back where their places are."""
    if not comments.before and not comments.after:
        return text
    lines = text.splitlines()
    out: list[str] = []
    for line, place in zip(lines, _places(lines)):
        if place is not None:
            indent = line[: len(line) - len(line.lstrip())]
            out += [indent + c for c in comments.before.get(place, [])]
            if place in comments.after:
                line = f"{line}  {comments.after[place]}"
        out.append(line)
    return "\n".join(out) + "\n"

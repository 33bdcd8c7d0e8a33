"""A strict checker of the Markdown tables a report writes (GitHub-flavoured): every table has
a header row, a separator row of ``---`` cells (``:`` for alignment) with as many cells, and
rows of that width; an escaped ``\\|`` is part of a cell."""

from __future__ import annotations

import re

SEPARATOR_CELL = re.compile(r"^\s*:?-{3,}:?\s*$")


def cells(line: str) -> list[str]:
    """The cells of a table line ``| a | b |`` (escaped pipes kept in their cell)."""
    text = line.strip()
    if not (text.startswith("|") and text.endswith("|")) or len(text) < 2:
        raise ValueError(f"a table line must start and end with '|': {line!r}")
    parts = re.split(r"(?<!\\)\|", text[1:-1])
    return [p.strip() for p in parts]


def tables(text: str) -> list[list[list[str]]]:
    """Every table in ``text`` as rows of cells (the header first, the separator left out);
    ``ValueError`` naming the line at the first malformed one."""
    out: list[list[list[str]]] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        if not lines[i].lstrip().startswith("|"):
            i += 1
            continue
        start = i
        block = []
        while i < len(lines) and lines[i].lstrip().startswith("|"):
            block.append(lines[i])
            i += 1
        if len(block) < 2:
            raise ValueError(f"line {start + 1}: a table needs a header and a separator row")
        head, sep = cells(block[0]), cells(block[1])
        if not all(SEPARATOR_CELL.match(c) for c in sep):
            raise ValueError(f"line {start + 2}: not a separator row: {block[1]!r}")
        if len(sep) != len(head):
            raise ValueError(f"line {start + 1}: a header of {len(head)} cells over a separator of {len(sep)}")
        rows = [head]
        for k, line in enumerate(block[2:], start=start + 3):
            row = cells(line)
            if len(row) != len(head):
                raise ValueError(f"line {k}: {len(row)} cells under a header of {len(head)}")
            rows.append(row)
        if start > 0 and lines[start - 1].strip():
            raise ValueError(f"line {start + 1}: a table needs a blank line before it")
        out.append(rows)
    return out

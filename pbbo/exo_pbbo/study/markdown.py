"""Markdown tables that render: one header row, a separator row with as many cells, and rows
of the same width (a cell's ``|`` escaped, a newline made a space)."""

from __future__ import annotations

from collections.abc import Sequence


def cell(value: object) -> str:
    """``value`` as one table cell."""
    text = "" if value is None else str(value)
    return text.replace("|", "\\|").replace("\r", " ").replace("\n", " ").strip()


def table(header: Sequence[object], rows: Sequence[Sequence[object]], right: Sequence[int] = ()) -> list[str]:
    """The lines of a GitHub-flavoured Markdown table; ``right``: the columns aligned right (numbers).

    A row of another width than the header is a programming error (``ValueError``)."""
    if not header:
        raise ValueError("a Markdown table needs at least one column")
    n = len(header)
    for r in rows:
        if len(r) != n:
            raise ValueError(f"a row of {len(r)} cells under a header of {n}: {list(r)!r}")
    sep = ["---:" if i in right else "---" for i in range(n)]
    return ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "|".join(sep) + "|"] + [
        "| " + " | ".join(cell(c) for c in r) + " |" for r in rows
    ]

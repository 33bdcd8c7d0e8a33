"""Text in terminal columns: names in any script line up (a Hangul or Han character takes
two columns, a combining accent none)."""

from __future__ import annotations

import unicodedata


def width(text: str) -> int:
    """Columns ``text`` takes in a terminal."""
    return sum(0 if unicodedata.combining(c) else 2 if unicodedata.east_asian_width(c) in "WF" else 1 for c in text)


def ljust(text: str, columns: int) -> str:
    """``text`` padded with spaces on the right to ``columns`` terminal columns (never cut)."""
    return text + " " * max(0, columns - width(text))

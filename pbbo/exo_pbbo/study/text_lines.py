"""Text files read one bounded line at a time.

A study's files come from other programs (a metabolic cart's export, a heart-rate strap's
recorded notifications): any file, of any size or kind, must end in one clear error naming its
line, having read no more than one line's bound into memory. :func:`bounded_lines` gives the
lines; :class:`LineProblem` says which line is not one, and how; each reader words the error
for its own file.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO


class LineProblem(ValueError):
    """Line ``n`` (from 1) is not a line of text within the bound; ``kind`` is ``"not text"``
    (a byte sequence that is not UTF-8), ``"too long"`` or ``"nul"`` (a NUL character)."""

    def __init__(self, n: int, kind: str) -> None:
        super().__init__(f"line {n}: {kind}")
        self.n = n
        self.kind = kind


#: what ``errors="surrogateescape"`` makes of a byte that is not UTF-8
_ESCAPED = re.compile("[\udc80-\udcff]")


def open_text(path: str | Path, encoding: str = "utf-8", newline: str | None = None) -> TextIO:
    """``path`` opened for :func:`bounded_lines`: a byte that is not UTF-8 is kept as an escape,
    so the line that holds it is the one named. ``OSError`` as :func:`open` raises it."""
    return open(path, encoding=encoding, errors="surrogateescape", newline=newline)  # noqa: SIM115 - the caller closes it


def bounded_lines(f: TextIO, max_chars: int) -> Iterator[tuple[int, str]]:
    """``(line number from 1, line)`` of ``f`` (from :func:`open_text`), each read at most
    ``max_chars`` characters at a time; :class:`LineProblem` at the first line longer than
    ``max_chars`` with its newline, or that holds a NUL or is not UTF-8. An ``OSError`` of the read passes through. (A file opened
    with ``errors="strict"`` instead is refused at the line being read when its decoder,
    which reads ahead, meets the byte.)"""
    n = 0
    while True:
        try:
            line = f.readline(max_chars + 1)
        except UnicodeDecodeError:
            raise LineProblem(n + 1, "not text") from None
        if not line:
            return
        n += 1
        if len(line) > max_chars:
            raise LineProblem(n, "too long")
        if "\0" in line:
            raise LineProblem(n, "nul")
        if _ESCAPED.search(line):
            raise LineProblem(n, "not text")
        yield n, line

"""The SHA-256 of a file, read in blocks: how a recording fetched from the exo is checked.

Both ends compute it the same way (the exo for ``info``, the laptop on the file it put
together), so it lives on the side both install.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from typing import BinaryIO

BLOCK_BYTES = 1 << 20


def sha256_of(f: BinaryIO, progress: Callable[[int], None] | None = None, limit: int | None = None) -> tuple[int, str]:
    """``(bytes read, hex SHA-256)`` of ``f`` from where it stands to its end, or of its next
    ``limit`` bytes at most (a file that grows while it is read is hashed as it was when its
    size was taken); ``progress`` is called with the bytes read so far after each block of
    :data:`BLOCK_BYTES`."""
    h = hashlib.sha256()
    size = 0
    while block := f.read(BLOCK_BYTES if limit is None else min(BLOCK_BYTES, limit - size)):
        h.update(block)
        size += len(block)
        if progress is not None:
            progress(size)
    return size, h.hexdigest()

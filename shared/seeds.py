"""Seeds of the project's generators: non-negative integers that SQLite can store.

numpy seeds its generators from ``[seed, ...]`` and refuses a negative seed only when a
number is first drawn; the session store keeps a seed as an SQLite INTEGER (at most
``2**63 - 1``). Both would fail late, after a session or a folder exists, so a seed is
checked where it enters: a constructor, a config file or a command line.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

#: The largest seed: SQLite's largest INTEGER.
MAX_SEED = 2**63 - 1


def check_seed(seed: Any) -> int:
    """``seed`` as an int; ``ValueError`` unless it is an integer from 0 to :data:`MAX_SEED`."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) <= MAX_SEED:
        raise ValueError(f"seed must be a non-negative integer of at most 2**63 - 1, got {seed!r}")
    return int(seed)


def seed_arg(text: str) -> int:
    """argparse ``type=`` for a seed (:func:`check_seed` on the integer ``text``)."""
    try:
        return check_seed(int(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer of at most 2**63 - 1, got {text!r}") from None

"""Seeds of the project's generators: non-negative integers that SQLite can store.

numpy refuses a negative seed when a generator is created from it, and the optimizers
create theirs at each proposal; the session store keeps a seed as an SQLite INTEGER (at
most ``2**63 - 1``). Both would fail late, after a session or a folder exists, so a seed
is checked where it enters: a constructor, the store, the daemon's ``simulation.seed`` or
a command line.
"""

from __future__ import annotations

import argparse
import operator
from typing import Any

#: The largest seed: SQLite's largest INTEGER.
MAX_SEED = 2**63 - 1


def check_seed(seed: Any) -> int:
    """``seed`` as an int; ``ValueError`` unless it is an integer (numpy's too) from 0 to :data:`MAX_SEED`."""
    try:
        value = operator.index(seed)  # int and numpy integers; not float, str or None
    except TypeError:
        value = None
    if isinstance(seed, bool) or value is None or not 0 <= value <= MAX_SEED:
        raise ValueError(f"seed must be a non-negative integer of at most 2**63 - 1, got {seed!r}")
    return value


def seed_arg(text: str) -> int:
    """argparse ``type=`` for a seed (:func:`check_seed` on the integer ``text``)."""
    try:
        return check_seed(int(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer of at most 2**63 - 1, got {text!r}") from None

"""Priors for a session built from the wearer's earlier sessions (other walking speeds)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class VotePrior:
    """Votes carried into a new session: ``(x0, x1, pref)`` with ``pref`` in {+1, -1}.

    ``noise_scale`` (> 0) multiplies their probit noise; ``x_start`` is where the session
    starts (the first proposal and the kernel's anchor), or None for the configured start.
    """

    votes: list[tuple[Array, Array, int]] = field(default_factory=list)
    noise_scale: float = 2.0
    x_start: Array | None = None

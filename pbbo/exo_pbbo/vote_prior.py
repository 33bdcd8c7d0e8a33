"""Votes a session starts with: carried over from elsewhere (e.g. the wearer's earlier speeds)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class VotePrior:
    """Votes carried into a new session: ``(x0, x1, pref, noise_scale)``, ``pref`` in {+1, -1}.

    ``x0`` and ``x1`` are parameter vectors of shape (d,); ``noise_scale`` (> 0) multiplies a
    vote's probit noise ``sigma_n``; ``x_start`` (d,) is where the session starts (the first
    proposal; the anchor of an anchored kernel), or None for the configured start.
    :func:`exo_pbbo.speed_prior.speed_prior` builds one from the wearer's earlier speeds.
    """

    votes: list[tuple[Array, Array, int, float]] = field(default_factory=list)
    x_start: Array | None = None

    def __post_init__(self) -> None:
        for i, v in enumerate(self.votes):
            if len(v) != 4 or v[2] not in (1, -1) or not (np.isfinite(v[3]) and v[3] > 0):
                raise ValueError(f"prior vote {i} must be (x0, x1, pref +1/-1, noise_scale > 0), got {v!r}")

"""A new walking speed starts from what the wearer's earlier speeds taught.

The paper's optimized profiles change smoothly with walking speed. A session at speed
``v`` therefore gets a prior from the wearer's earlier sessions (:class:`EarlierSession`):

1. **Where to start.** Each earlier session's recommendation ``x_k`` at speed ``v_k`` is a
   point of the wearer's optimum-vs-speed curve. With two or more speeds a weighted
   least-squares line through them (per parameter) is evaluated at ``v``, its slope shrunk
   by ``trend_shrink`` (an extrapolated slope from two noisy optima is itself noisy); with
   one speed the start is that speed's optimum. The start, clipped into the safe box, is
   the session's first proposal (and its kernel's anchor with ``kernel: anchored``).
2. **What shape to expect.** Every vote of session ``k`` is *transported* to speed ``v``:
   the pair ``(a, b)`` becomes ``(a + d_k, b + d_k)`` with ``d_k = x_hat(v) - x_hat(v_k)``,
   the shift of the fitted optimum, i.e. the wearer is assumed to like at ``v`` what it
   liked at ``v_k`` moved along with its optimum. Pairs that leave the safe box are
   dropped. A transported vote is softer evidence than today's: its probit noise is
   ``noise_scale * (1 + |v - v_k| / speed_scale_mps)`` times ``sigma_n``; how much they
   count beyond that is chosen during the session by how well they predict its own votes
   (:mod:`exo_pbbo.prior_weight`).

The GP of the new session then starts from those votes and the new votes refine it, so
the second and third speeds need fewer comparisons. :func:`profile_at_speed` answers the
table at any speed between (or near) the measured ones from the same construction.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from exo_pbbo.optimizer import PbBO
from exo_pbbo.settings import SpeedPriorSettings
from exo_pbbo.vote_prior import VotePrior

Array = NDArray[np.float64]


@dataclass(frozen=True)
class EarlierSession:
    """One earlier session of the wearer: its speed (m/s), optimization votes and recommendation."""

    speed_mps: float
    votes: list[tuple[Array, Array, int]]
    best: Array

    def __post_init__(self) -> None:
        if not (np.isfinite(self.speed_mps) and self.speed_mps > 0):
            raise ValueError(f"an earlier session needs a speed > 0 m/s, got {self.speed_mps!r}")
        b = np.asarray(self.best, dtype=float)
        if b.ndim != 1 or not np.all(np.isfinite(b)):
            raise ValueError(f"an earlier session's best must be a finite parameter vector, got {self.best!r}")
        for i, v in enumerate(self.votes):
            if len(v) != 3 or v[2] not in (-1, 0, 1):
                raise ValueError(f"vote {i} of the session at {self.speed_mps:g} m/s must be (x0, x1, pref in -1/0/+1), got {v!r}")


def optimum_trend(sessions: Sequence[EarlierSession], trend_shrink: float) -> tuple[Array, Array, float]:
    """``(intercept, slope, v_mean)`` of the optimum-vs-speed line: ``x_hat(v) = intercept + slope (v - v_mean)``.

    The slope (parameter units per m/s) is the least-squares one times ``trend_shrink``;
    it is zero with a single speed.
    """
    if not sessions:
        raise ValueError("the optimum trend needs at least one earlier session")
    if not 0.0 <= trend_shrink <= 1.0:
        raise ValueError(f"trend_shrink must be in [0, 1], got {trend_shrink}")
    v = np.array([s.speed_mps for s in sessions], dtype=float)
    x = np.array([np.asarray(s.best, dtype=float) for s in sessions])
    v_mean = float(v.mean())
    centre = x.mean(axis=0)
    dv = v - v_mean
    if np.ptp(v) < 1e-9:
        return centre, np.zeros(x.shape[1]), v_mean
    slope = (dv @ (x - centre)) / float(dv @ dv)
    return centre, trend_shrink * slope, v_mean


def speed_prior(sessions: Sequence[EarlierSession], speed_mps: float, bounds: ArrayLike, settings: SpeedPriorSettings) -> VotePrior | None:
    """The prior for a session at ``speed_mps`` from ``sessions`` (None if there are none)."""
    if not (np.isfinite(speed_mps) and speed_mps > 0):
        raise ValueError(f"speed_mps must be > 0, got {speed_mps!r}")
    if not (settings.noise_scale > 0 and settings.speed_scale_mps > 0):
        raise ValueError("noise_scale and speed_scale_mps must be > 0")
    if not sessions:
        return None
    box = np.asarray(bounds, dtype=float)
    lo, hi = box[:, 0], box[:, 1]
    intercept, slope, v_mean = optimum_trend(sessions, settings.trend_shrink)

    def x_hat(v: float) -> Array:
        return intercept + slope * (v - v_mean)

    target = x_hat(speed_mps)
    start = np.clip(target, lo + 0.01 * (hi - lo), hi - 0.01 * (hi - lo))
    votes: list[tuple[Array, Array, int, float]] = []
    for s in sessions:
        shift = target - x_hat(s.speed_mps)
        scale = settings.noise_scale * (1.0 + abs(speed_mps - s.speed_mps) / settings.speed_scale_mps)
        for a, b, p in s.votes:
            a2 = np.asarray(a, dtype=float) + shift
            b2 = np.asarray(b, dtype=float) + shift
            if np.any(a2 < lo) or np.any(a2 > hi) or np.any(b2 < lo) or np.any(b2 > hi) or np.array_equal(a2, b2):
                continue
            for q in (1, -1) if p == 0 else (p,):  # "no preference" = two opposite votes
                votes.append((a2, b2, q, scale))
    return VotePrior(votes, start)


def profile_at_speed(
    sessions: Sequence[EarlierSession], speed_mps: float, bounds: ArrayLike, settings: SpeedPriorSettings, **pbbo: Any
) -> Array:
    """The recommended profile at any speed: a PbBO built from every session's votes transported there.

    ``pbbo`` are :class:`exo_pbbo.optimizer.PbBO` hyperparameters. With no sessions: a ValueError.
    """
    prior = speed_prior(sessions, speed_mps, bounds, settings)
    if prior is None:
        raise ValueError("profile_at_speed needs at least one earlier session")
    if not prior.votes:
        return np.asarray(prior.x_start, dtype=float).copy()
    opt = PbBO(bounds, prior=prior, **pbbo)
    pool = opt.recommendation_pool()
    mean, _ = opt.predict(pool)
    return pool[int(np.argmax(mean))].copy()

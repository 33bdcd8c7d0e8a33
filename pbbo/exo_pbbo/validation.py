"""The paper's validation protocol (eq. 26) and the benchmark's true validation accuracy."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from exo_pbbo.sampling import uniform

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ValidationPair:
    """One blind comparison: options A and B; ``optimized_is_a`` is never shown to the wearer."""

    a: Array
    b: Array
    optimized_is_a: bool

    def optimized_won(self, pref: int) -> bool:
        """True if the vote ``pref`` (+1 A, -1 B, 0 none) chose the optimized profile."""
        return (pref == 1 and self.optimized_is_a) or (pref == -1 and not self.optimized_is_a)


def validation_pairs(x_best: ArrayLike, bounds: ArrayLike, k: int, rng: np.random.Generator) -> list[ValidationPair]:
    """``k`` pairs of the recommendation against uniform random safe profiles, order shuffled."""
    best = np.asarray(x_best, dtype=float)
    rand = uniform(np.asarray(bounds, dtype=float), k, rng)
    flips = rng.random(k) < 0.5
    return [ValidationPair(best.copy(), r, True) if f else ValidationPair(r, best.copy(), False) for r, f in zip(rand, flips)]


def validation_accuracy(pairs: list[ValidationPair], prefs: list[int]) -> float:
    """VA = C_opt / C_total (eq. 26). A "no preference" answer counts in C_total only."""
    if len(pairs) != len(prefs) or not pairs:
        raise ValueError("need one vote per validation pair, and at least one pair")
    return sum(p.optimized_won(v) for p, v in zip(pairs, prefs)) / len(pairs)


def true_validation_accuracy(utility, x_best: ArrayLike, bounds: ArrayLike, n: int = 2000, seed: int = 12345) -> float:
    """Share of ``n`` random safe profiles whose true utility is below the recommendation's."""
    rand = uniform(np.asarray(bounds, dtype=float), n, np.random.default_rng(seed))
    u_best = utility(np.atleast_2d(x_best))[0]
    return float(np.mean(utility(rand) < u_best))


def va_in_words(va: float | None, pairs: int) -> str:
    """``va`` for a person, with how coarse it is when it rests on fewer than the paper's 5
    pairs: "0.00 (one validation pair: VA can only be 0 or 1)"; None is "none (no validation)"."""
    if va is None:
        return "none (no validation)"
    if pairs == 1:
        return f"{va:.2f} (one validation pair: VA can only be 0 or 1)"
    if 1 < pairs < 5:
        return f"{va:.2f} (from {pairs} validation pairs: VA moves in steps of {1 / pairs:.2f})"
    return f"{va:.2f}"

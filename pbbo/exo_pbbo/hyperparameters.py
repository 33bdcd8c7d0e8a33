"""Learning the kernel's length scale and the probit noise from the votes (type-II MAP on a grid).

For each ``(theta, sigma_n)`` of a small fixed grid, the Laplace GP is fitted and scored by
its approximate log evidence (:attr:`exo_pbbo.preference_gp.PreferenceGP.log_evidence`) plus
a log-normal prior centred on the configured ``theta`` and ``sigma_n``:

``score = log p(votes | theta, sigma_n) - (ln(theta/theta_0))^2 / (2 s^2) - (ln(sigma_n/sigma_0))^2 / (2 s^2)``.

The best-scoring fit is the model. Why a grid and a prior: twenty binary votes say little
about a length scale, so a gradient search on the evidence wanders (and is not
reproducible to the bit), while a handful of points on a log grid is cheap (each fit is
an m x m Newton, m the number of votes), has a bounded cost (grid size x one fit), and is
a pure function of the votes, so a replayed session selects the same values. The prior
keeps the choice at the configured values until the votes clearly say otherwise.

The fits along the grid are warm-started from the neighbouring grid point's solution in
a fixed order, which cuts the Newton iterations about in half without making the result
depend on anything but the votes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from exo_pbbo.preference_gp import PreferenceGP


@dataclass(frozen=True)
class Selection:
    """The chosen hyperparameters, the fitted model with them, and every grid point's score."""

    theta: float
    sigma_n: float
    model: PreferenceGP
    scores: dict[tuple[float, float], float]


@dataclass(frozen=True)
class EvidenceGrid:
    """A log grid around ``theta0``/``sigma0`` with a log-normal prior of width ``prior_sd`` (ln units)."""

    theta0: float
    sigma0: float
    theta_factors: tuple[float, ...]
    sigma_factors: tuple[float, ...]
    prior_sd: float

    def __post_init__(self) -> None:
        if not (self.theta0 > 0 and self.sigma0 > 0 and self.prior_sd > 0):
            raise ValueError(f"theta0, sigma0 and prior_sd must be > 0, got {self.theta0}, {self.sigma0}, {self.prior_sd}")
        for name in ("theta_factors", "sigma_factors"):
            f = getattr(self, name)
            if not f or any(not v > 0 for v in f):
                raise ValueError(f"{name} must be a non-empty list of numbers > 0, got {list(f)}")

    @property
    def size(self) -> int:
        return len(self.theta_factors) * len(self.sigma_factors)

    def log_prior(self, theta: float, sigma_n: float) -> float:
        a = np.log(theta / self.theta0) / self.prior_sd
        b = np.log(sigma_n / self.sigma0) / self.prior_sd
        return float(-0.5 * (a * a + b * b))

    def select(self, data: PreferenceGP) -> Selection:
        """Fit ``data``'s votes at every grid point; return the best by evidence + prior."""
        scores: dict[tuple[float, float], float] = {}
        best: tuple[float, float, float, PreferenceGP] | None = None
        thetas = sorted(self.theta0 * f for f in self.theta_factors)
        sigmas = sorted(self.sigma0 * f for f in self.sigma_factors)
        row_start: np.ndarray | None = None
        prev_sigma = sigmas[0]
        for sigma in sigmas:
            # f = Sigma A^T beta and A scales with 1/sigma: beta * sigma keeps f when sigma changes.
            start = None if row_start is None else row_start * (sigma / prev_sigma)
            lik = data.likelihood.with_sigma(sigma)
            for j, theta in enumerate(thetas):
                gp = data.with_hyperparameters(data.kernel.with_theta(theta), lik).fit(start)
                score = gp.log_evidence + self.log_prior(theta, sigma)
                scores[(theta, sigma)] = score
                if best is None or score > best[0]:
                    best = (score, theta, sigma, gp)
                start = gp.beta
                if j == 0:
                    row_start = start
            prev_sigma = sigma
        assert best is not None
        return Selection(best[1], best[2], best[3], scores)

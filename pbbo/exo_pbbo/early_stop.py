"""Stopping a session early once the model is confident in its recommendation.

The rule (:class:`ConfidenceStop`): after at least ``min_votes`` votes, stop when the
model's own *expected validation accuracy* of its recommendation has been at least
``expected_va`` for ``patience`` votes in a row. The expected validation accuracy is what
the true validation accuracy would be if the posterior were right:

``EVA = mean over probe profiles x of Phi((m(best) - m(x)) / sqrt(c^2(best) + c^2(x)))``

with ``m``, ``c`` the posterior mean and standard deviation of the latent utility and the
probes a fixed set of uniform random safe profiles (the same for every vote, so the
rule is a function of the votes and a replayed session stops at the same vote). The
covariance between ``best`` and a probe is left out, which overstates the uncertainty
of their difference: the rule errs towards asking more.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr

from exo_pbbo.optimizer import PbBO
from exo_pbbo.sampling import uniform
from exo_protocol.seeds import check_seed

Array = NDArray[np.float64]


def expected_validation_accuracy(opt: PbBO, probes: ArrayLike) -> float:
    """The model's expected validation accuracy of ``opt.best()`` against ``probes`` (n, d)."""
    best = opt.best()
    m_b, s_b = opt.predict(best[None, :])
    m, s = opt.predict(np.asarray(probes, dtype=float))
    z = (m_b[0] - m) / np.sqrt(s_b[0] ** 2 + s**2 + 1e-12)
    return float(np.mean(ndtr(z)))


@dataclass
class ConfidenceStop:
    """Stateful stop rule: call :meth:`update` once after each vote, in order."""

    bounds: ArrayLike
    min_votes: int = 6
    expected_va: float = 0.9
    patience: int = 2
    n_probes: int = 500
    seed: int = 0
    streak: int = field(default=0, init=False)
    last_eva: float = field(default=float("nan"), init=False)

    def __post_init__(self) -> None:
        if self.min_votes < 1 or self.patience < 1 or self.n_probes < 1:
            raise ValueError(f"min_votes, patience and n_probes must be >= 1, got {self.min_votes}, {self.patience}, {self.n_probes}")
        if not 0.0 < self.expected_va <= 1.0:
            raise ValueError(f"expected_va must be in (0, 1], got {self.expected_va}")
        self.seed = check_seed(self.seed)
        self.probes = uniform(np.asarray(self.bounds, dtype=float), self.n_probes, np.random.default_rng([self.seed, 2718]))

    def update(self, opt: PbBO) -> bool:
        """True if the session should stop after the votes ``opt`` has seen."""
        self.last_eva = expected_validation_accuracy(opt, self.probes)
        self.streak = self.streak + 1 if self.last_eva >= self.expected_va else 0
        return opt.t >= self.min_votes and self.streak >= self.patience

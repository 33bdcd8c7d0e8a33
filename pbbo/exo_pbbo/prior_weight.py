"""How much the votes carried over from other speeds count, chosen by today's votes.

A speed-aware session (:mod:`exo_pbbo.speed_prior`) starts with votes transported from the
wearer's earlier speeds. They help while the session has few votes of its own, and they
mislead when the wearer's liking did not move as the prior assumed (it drifted, or its
optimum moved differently than the fitted trend). So the weight of the transported votes
is a hyperparameter, chosen after every vote by how well the prior *predicts today's
votes*:

``score(c) = log p(all votes | c) - log p(transported votes | c)`` (Laplace evidence),

the conditional evidence of the session's own votes given the transported ones, whose
probit noise is multiplied by ``c`` (a factor of 0 leaves them out; the score is then the
evidence of the session's votes alone). The factor of highest score is used. Until the
session has ``min_votes`` GP votes of its own (a "no preference" counts 2) the first factor
is used: with none every factor scores the same, and one or two say little. From
``drop_after`` GP votes of its own on (0: never), the carried votes are left out whatever
the scores: by then the session's votes alone locate the optimum, and the carried ones can
only pull it towards where the earlier speeds put it. On two draws of simulated tuning
wearers, leaving them out from 14 own votes on raised both the final VA and the votes
saved (``docs/decisions/pbbo-generalization.md``).

Both terms are fitted at the configured ``theta`` and ``sigma_n``; the evidence grid
(:mod:`exo_pbbo.hyperparameters`) then runs on the weighted votes. The transported votes'
evidence depends on the prior alone: it is computed once per factor, before the session's
first vote (:meth:`PriorWeighting.for_prior`), so a replayed session scores every factor
bit for bit as the live one did. Cost: one fit of all the votes per factor and vote.

A factor of 0 takes the carried votes out of the model; their profiles stay among the
points the model was fitted on (so among the candidates and the recommendation's pool),
with no vote on them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from exo_pbbo.preference_gp import PreferenceGP


@dataclass
class PriorWeighting:
    """Chooses the noise factor of the first ``n_prior`` votes of a :class:`PreferenceGP`.

    ``factors``: the candidates (dimensionless, >= 0; 0 = without the transported votes).
    ``min_votes``: GP votes of the session's own (a "no preference" counts 2) before the
    choice is made. ``drop_after``: GP votes of its own from which the carried votes are
    left out (factor 0), whatever the scores; 0 never.
    """

    n_prior: int
    factors: tuple[float, ...]
    min_votes: int = 2
    drop_after: int = 0
    prior_evidence: dict[float, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.n_prior < 0:
            raise ValueError(f"n_prior must be >= 0, got {self.n_prior}")
        if not self.factors or any(not (f >= 0) for f in self.factors):
            raise ValueError(f"factors must be a non-empty list of numbers >= 0, got {list(self.factors)}")
        if self.min_votes < 1:
            raise ValueError(f"min_votes must be >= 1, got {self.min_votes}")
        if self.drop_after < 0:
            raise ValueError(f"drop_after must be >= 0 (0: never), got {self.drop_after}")

    @classmethod
    def for_prior(cls, prior: PreferenceGP, factors: tuple[float, ...], min_votes: int = 2, drop_after: int = 0) -> PriorWeighting:
        """The weighting of a session whose model holds only the carried votes so far (``prior``),
        with the carried votes' evidence at every factor worked out from them alone."""
        w = cls(prior.n_votes, factors, min_votes, drop_after)
        for factor in w.factors:
            if factor != 0 and factor not in w.prior_evidence:
                w.prior_evidence[factor] = w.weighted(prior, factor).fit().log_evidence
        return w

    def weighted(self, data: PreferenceGP, factor: float) -> PreferenceGP:
        """``data`` with its transported votes' noise times ``factor`` (0: without them), not yet fitted."""
        if factor == 0:
            return data.without_votes(set(range(self.n_prior)))
        return data.with_scaled_votes(self.n_prior, factor)

    def _prior_log_evidence(self, weighted: PreferenceGP, factor: float) -> float:
        if factor == 0:
            return 0.0
        if factor not in self.prior_evidence:  # not made by for_prior: from the carried votes of ``weighted``
            prior_only = weighted.without_votes(set(range(self.n_prior, weighted.n_votes))).fit()
            self.prior_evidence[factor] = prior_only.log_evidence
        return self.prior_evidence[factor]

    def choose(self, data: PreferenceGP) -> tuple[float, PreferenceGP, dict[float, float]]:
        """``(factor, votes at that factor (fitted), score of every factor)`` for ``data``.

        ``data`` holds the ``n_prior`` transported votes first, then the session's own.
        """
        own = data.n_votes - self.n_prior
        if own < 0:
            raise ValueError(f"data has {data.n_votes} votes, fewer than the {self.n_prior} transported ones")
        if self.n_prior and self.drop_after and own >= self.drop_after:
            return 0.0, self.weighted(data, 0.0).fit(), {}
        if self.n_prior == 0 or own < self.min_votes:
            return self.factors[0], self.weighted(data, self.factors[0]).fit(), {}
        scores: dict[float, float] = {}
        best: tuple[float, float, PreferenceGP] | None = None
        for factor in self.factors:
            gp = self.weighted(data, factor).fit()
            score = gp.log_evidence - self._prior_log_evidence(gp, factor)
            scores[factor] = score
            if best is None or score > best[0]:
                best = (score, factor, gp)
        assert best is not None
        return best[1], best[2], scores

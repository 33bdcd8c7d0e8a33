"""When a session's optimization votes end: a fixed count (the paper) or once the recommendation is settled.

A rule is told about each optimization vote in order (:meth:`StoppingRule.update`) and answers
with a :class:`StopState`: stop now or not, the likely number of optimization votes in all,
and, once stopped, why. Every rule stops at the protocol's ``votes`` at the latest.

:class:`Settled` (the default, ``protocol.stopping.rule: settled``) stops after vote ``t`` when

* ``t >= min_votes``;
* the recommendation has not moved beyond ``jnd_nm`` for the last ``settled_votes`` votes:
  the torque curve of the recommendation after vote ``t`` is within ``jnd_nm`` of the
  recommendation after each of votes ``t - 1 ... t - settled_votes`` (:func:`curve_distance_nm`,
  the RMS over the gait cycle of the difference of the two curves of
  :func:`exo_protocol.profile_curve.torque_curves`, in Nm of interaction torque);
* the model's probability that the recommendation beats the next candidate is at least
  ``p_beats``: ``P(f(best) > f(c))`` under the Laplace posterior of the latent utility, with
  their covariance (:func:`probability_beats`), where ``c`` is the profile of the next proposed
  pair farther from the recommendation (the upper-confidence-bound explorer ``x_{t,0}``, the
  most promising profile the optimizer would still try).

Everything is a function of the votes (the recommendation, the next pair and the posterior
are), so a replayed session stops at the same vote. The design and the tuning are in
``docs/decisions/stopping-rule.md``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr

from exo_protocol.profile_curve import torque_curves

if TYPE_CHECKING:
    from exo_pbbo.optimizer import PbBO
    from exo_pbbo.settings import StoppingSettings

Array = NDArray[np.float64]

#: Gait phases (%) at which two torque curves are compared.
PHASES = np.linspace(0.0, 100.0, 101)


def curve_distance_nm(x: ArrayLike, y: ArrayLike) -> float:
    """RMS over the gait cycle (0-100 %, 101 points) of the difference of the torque curves of
    profiles ``x`` and ``y`` (Nm of interaction torque)."""
    c = torque_curves(np.vstack([np.asarray(x, dtype=float), np.asarray(y, dtype=float)]), PHASES)
    return float(np.sqrt(np.mean((c[0] - c[1]) ** 2)))


def settled_for(recommendations: Sequence[ArrayLike], jnd_nm: float) -> int:
    """For how many of the latest votes the recommendation has stayed within ``jnd_nm`` (Nm) of
    the last one: the largest ``k`` with ``curve_distance_nm(r[-1], r[-1 - j]) <= jnd_nm`` for
    every ``j`` in 1..k. ``recommendations``: the recommendation after each vote, in order."""
    if not recommendations:
        return 0
    last = recommendations[-1]
    k = 0
    for r in reversed(recommendations[:-1]):
        if curve_distance_nm(last, r) > jnd_nm:
            break
        k += 1
    return k


def probability_beats(mean: ArrayLike, cov: ArrayLike) -> float:
    """``P(f_0 > f_1)`` for a Gaussian ``(f_0, f_1)`` with ``mean`` (2,) and covariance ``cov`` (2, 2)
    (latent utility units; no probit noise: the question is which is better, not how a vote goes)."""
    m = np.asarray(mean, dtype=float)
    c = np.asarray(cov, dtype=float)
    var = max(float(c[0, 0] + c[1, 1] - 2.0 * c[0, 1]), 1e-12)
    return float(ndtr((m[0] - m[1]) / np.sqrt(var)))


def challenger(best: ArrayLike, pair: tuple[ArrayLike, ArrayLike], bounds: ArrayLike) -> Array:
    """The profile of ``pair`` farther from ``best`` (RMS share of the ranges of ``bounds``)."""
    b = np.asarray(bounds, dtype=float)
    span = b[:, 1] - b[:, 0]
    x = np.asarray(best, dtype=float)
    a0, a1 = (np.asarray(p, dtype=float) for p in pair)
    d0 = float(np.sqrt(np.mean(((a0 - x) / span) ** 2)))
    d1 = float(np.sqrt(np.mean(((a1 - x) / span) ** 2)))
    return a0 if d0 >= d1 else a1


def beats_next(opt: PbBO, best: ArrayLike, pair: tuple[ArrayLike, ArrayLike]) -> float:
    """The model's probability that ``best`` beats the next candidate of ``pair`` (:func:`challenger`)."""
    c = challenger(best, pair, opt.bounds)
    mean, cov = opt.gp.predict_joint(np.vstack([np.asarray(best, dtype=float), c]))
    return probability_beats(mean, cov)


def expected_va_joint(opt: PbBO, best: ArrayLike, probes: ArrayLike) -> float:
    """The model's expected validation accuracy of ``best``: the mean over ``probes`` (n, d) of
    ``P(f(best) > f(x))`` under the posterior, with the covariance of ``best`` and each probe."""
    gp = opt.gp
    x = np.vstack([np.asarray(best, dtype=float)[None, :], np.asarray(probes, dtype=float)])
    mean, var = gp.predict(x)
    cross = gp.predict_cross(x[:1], x[1:])[0]
    d_var = np.maximum(var[0] + var[1:] - 2.0 * cross, 1e-12)
    return float(np.mean(ndtr((mean[0] - mean[1:]) / np.sqrt(d_var))))


def wins_near(history: Sequence[tuple[ArrayLike, ArrayLike, int]], best: ArrayLike, jnd_nm: float) -> int:
    """Votes of ``history`` ``(a, b, pref)`` in which a profile within ``jnd_nm`` of ``best`` (curve
    distance, Nm) was preferred or tied with the other."""
    n = 0
    for a, b, p in history:
        if (p >= 0 and curve_distance_nm(a, best) <= jnd_nm) or (p <= 0 and curve_distance_nm(b, best) <= jnd_nm):
            n += 1
    return n


@dataclass(frozen=True)
class StopState:
    """What a rule says after ``votes`` optimization votes."""

    votes: int
    stop: bool
    likely_total: int  # optimization votes the session will likely use in all
    reason: str = ""  # why it stopped ('' while it goes on)
    settled_for: int = 0  # votes the recommendation has stayed within the JND
    p_beats: float | None = None  # P(recommendation beats the next candidate)

    def text(self, validation_pairs: int) -> str:
        """One line for the clinician: the reason once stopped, else the likely length."""
        if self.stop:
            return self.reason
        then = f", then {validation_pairs} validation pairs" if validation_pairs else ""
        return f"likely done in about {self.likely_total} comparisons{then}"


def settled_decision(votes: int, settled: int, p: float | None, s: StoppingSettings, max_votes: int) -> StopState:
    """The :class:`Settled` rule as a pure function of the vote count, :func:`settled_for` and
    :func:`probability_beats` (None: not known, counts as not high)."""
    jnd = f"{s.jnd_nm:g} Nm"
    if votes >= max_votes:
        why = f"stopped after {votes} comparisons: the protocol's maximum"
        return StopState(votes, True, votes, why, settled, p)
    sure = p is not None and p >= s.p_beats
    if votes >= s.min_votes and settled >= s.settled_votes and sure:
        for_votes = f"{settled} vote{'' if settled == 1 else 's'}"
        why = (
            f"stopped after {votes} comparisons: the recommendation has not moved beyond {jnd} for {for_votes}"
            f" and beats the next candidate with p = {p:.2f}"
        )
        return StopState(votes, True, votes, why, settled, p)
    remaining = max(s.settled_votes - settled, 0 if sure else 1, s.min_votes - votes, 1)
    likely = min(max_votes, max(votes + remaining, s.typical_votes))
    return StopState(votes, False, likely, "", settled, p)


def first_stop(recommendations: Sequence[ArrayLike], p_beats: Sequence[float | None], s: StoppingSettings, max_votes: int) -> int:
    """The vote at which :class:`Settled` stops a session whose recommendation after vote ``t`` was
    ``recommendations[t - 1]`` and probability ``p_beats[t - 1]`` (``len`` if it never does)."""
    n = min(len(recommendations), max_votes)
    for t in range(1, n + 1):
        if settled_decision(t, settled_for(recommendations[:t], s.jnd_nm), p_beats[t - 1], s, max_votes).stop:
            return t
    return n


class StoppingRule(ABC):
    """Told each optimization vote in order; says when the votes end (at ``max_votes`` at the latest)."""

    max_votes: int

    @abstractmethod
    def update(self, opt: PbBO) -> StopState:
        """The state after the votes ``opt`` has seen (call once after each vote, in order)."""

    @abstractmethod
    def state(self, votes: int) -> StopState:
        """The state before the next vote, ``votes`` votes in (no model needed)."""


@dataclass
class FixedVotes(StoppingRule):
    """The paper's protocol: always ``max_votes`` optimization votes."""

    max_votes: int = 20

    def update(self, opt: PbBO) -> StopState:
        return self.state(opt.t)

    def state(self, votes: int) -> StopState:
        if votes >= self.max_votes:
            return StopState(votes, True, self.max_votes, f"stopped after {votes} comparisons: the protocol's fixed length")
        return StopState(votes, False, self.max_votes)


@dataclass
class Settled(StoppingRule):
    """Stop once the recommendation is settled (module docstring); at ``max_votes`` at the latest."""

    settings: StoppingSettings
    max_votes: int = 20
    recommendations: list[Array] = field(default_factory=list, init=False)
    last: StopState | None = field(default=None, init=False)

    def update(self, opt: PbBO) -> StopState:
        best = opt.best()
        self.recommendations.append(best)
        p = beats_next(opt, best, opt.propose()) if opt.t < self.max_votes else None
        self.last = settled_decision(opt.t, settled_for(self.recommendations, self.settings.jnd_nm), p, self.settings, self.max_votes)
        return self.last

    def state(self, votes: int) -> StopState:
        if self.last is not None and self.last.votes == votes:
            return self.last
        return settled_decision(votes, 0, None, self.settings, self.max_votes)


def rule_for(s: StoppingSettings, max_votes: int) -> StoppingRule:
    """The rule ``protocol.stopping`` names, ending at ``max_votes`` (``protocol.votes``) at the latest."""
    if s.rule == "fixed":
        return FixedVotes(max_votes)
    return Settled(s, max_votes)

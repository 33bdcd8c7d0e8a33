"""The weight of votes carried from other speeds, chosen by how well they predict the session's votes."""

import numpy as np
import pytest

from exo_pbbo import PbBO
from exo_pbbo.kernels import RBF, KernelSpace
from exo_pbbo.likelihood import ProbitPreferenceLikelihood
from exo_pbbo.preference_gp import PreferenceGP
from exo_pbbo.prior_weight import PriorWeighting
from exo_pbbo.vote_prior import VotePrior
from exo_protocol.safe_bounds import SafeBounds

B = SafeBounds().array()
SPAN = B[:, 1] - B[:, 0]
IDEAL = B[:, 0] + 0.3 * SPAN


def utility(x):
    return -np.sum(((np.atleast_2d(x) - IDEAL) / SPAN) ** 2, axis=1)


def pairs(n, seed):
    rng = np.random.default_rng(seed)
    return [(B[:, 0] + SPAN * rng.random(6), B[:, 0] + SPAN * rng.random(6)) for _ in range(n)]


def truthful(a, b):
    return 1 if utility(a)[0] > utility(b)[0] else -1


def votes_gp(prior_pairs, own_pairs, own_sign):
    """Carried votes (truthful, noise x2) first, then the session's (truthful x own_sign)."""
    gp = PreferenceGP(RBF(8.0, KernelSpace.for_bounds(B, "unit")), ProbitPreferenceLikelihood(0.1))
    for a, b in prior_pairs:
        gp.add_vote(a, b, truthful(a, b), 2.0)
    for a, b in own_pairs:
        gp.add_vote(a, b, own_sign * truthful(a, b))
    return gp


@pytest.mark.parametrize("own_sign", [1, -1])
def test_carried_votes_are_kept_when_they_predict_todays_and_left_out_when_they_contradict(own_sign):
    shared = pairs(12, 0)
    gp = votes_gp(shared, shared[:8] + pairs(4, 1), own_sign)
    weighting = PriorWeighting(12, (1.0, 3.0, 10.0, 0.0))
    factor, model, scores = weighting.choose(gp)
    assert set(scores) == {1.0, 3.0, 10.0, 0.0} and factor == max(scores, key=scores.get)
    if own_sign == 1:
        assert factor in (1.0, 3.0) and scores[factor] > scores[0.0] + 1.0 and model.n_votes == 24
    else:
        assert factor == 0.0 and model.n_votes == 12
    # The model follows today's votes either way.
    winners = [a if own_sign * truthful(a, b) == 1 else b for a, b in shared[:8]]
    losers = [b if own_sign * truthful(a, b) == 1 else a for a, b in shared[:8]]
    assert np.mean(model.predict(np.array(winners))[0] > model.predict(np.array(losers))[0]) >= 0.75


def test_before_enough_votes_of_its_own_the_first_factor_is_used():
    shared = pairs(12, 0)
    weighting = PriorWeighting(12, (3.0, 0.0), min_votes=3)
    factor, model, scores = weighting.choose(votes_gp(shared, shared[:2], -1))
    assert (factor, scores, model.n_votes) == (3.0, {}, 14)
    with pytest.raises(ValueError, match="fewer than the 12 transported"):
        weighting.choose(votes_gp(shared[:5], [], 1))
    for bad, words in (({"factors": ()}, "non-empty"), ({"factors": (1.0, -1.0)}, ">= 0"), ({"min_votes": 0}, "min_votes")):
        with pytest.raises(ValueError, match=words):
            PriorWeighting(**({"n_prior": 2, "factors": (1.0,)} | bad))


def test_pbbo_weighs_a_contradicting_prior_down_and_replays_the_choice():
    carried = [(a, b, -truthful(a, b), 2.0) for a, b in pairs(20, 2)]  # a prior that says the opposite of the wearer
    prior = VotePrior(carried, IDEAL + 0.2 * SPAN)
    weighted_u, fixed_u = [], []
    opt = None
    for seed in range(8):
        opt = PbBO(B, seed=seed, prior=prior, n_candidates=300)
        assert opt.prior_factor == 1.0  # no vote of its own yet: the prior as given
        for _ in range(10):
            a, b = opt.propose()
            opt.observe(a, b, truthful(a, b))
        assert opt.prior_factor in (10.0, 3.0, 0.0)  # weighed down
        fixed = PbBO(B, seed=seed, prior=prior, n_candidates=300, prior_weighting="fixed")
        for a, b, p in opt.history:
            fixed.observe(a, b, p)
        assert fixed.prior_factor is None
        weighted_u.append(utility(opt.best())[0])
        fixed_u.append(utility(fixed.best())[0])
    # same votes: the weighted model recommends better, in the mean and in most sessions
    assert np.mean(weighted_u) > np.mean(fixed_u) and np.sum(np.array(weighted_u) > fixed_u) >= 6
    again = PbBO(B, seed=7, prior=prior, n_candidates=300)  # the last session of the loop, replayed
    assert opt is not None
    for a, b, p in opt.history:
        again.observe(a, b, p)
    assert again.prior_factor == opt.prior_factor
    np.testing.assert_array_equal(again.propose()[0], opt.propose()[0])
    assert PbBO(B, seed=1).prior_factor is None  # no prior, nothing to weigh


@pytest.mark.parametrize(
    ("kw", "words"),
    [
        ({"prior_noise_factors": []}, r"PbBO\.prior_noise_factors: expected at least one factor"),
        ({"prior_noise_factors": [1.0, -3.0]}, r"PbBO\.prior_noise_factors\[1\]: expected a value >= 0"),
        ({"prior_weighting": "average"}, r"PbBO\.prior_weighting: expected one of 'evidence', 'fixed'"),
        ({"prior_min_votes": 0}, r"PbBO\.prior_min_votes: expected a value >= 1"),
        ({"prior_drop_after": -1}, r"PbBO\.prior_drop_after: expected a value >= 0"),
    ],
)
def test_bad_prior_weighting_settings_name_the_key(kw, words):
    with pytest.raises(ValueError, match=words):
        PbBO(B, **kw)


def test_carried_votes_that_predict_todays_are_left_out_from_drop_after_own_votes_on():
    shared = pairs(12, 0)
    weighting = PriorWeighting(12, (1.0, 3.0, 10.0, 0.0), drop_after=6)
    factor, model, scores = weighting.choose(votes_gp(shared, shared[:5], 1))  # 5 own votes: scored
    assert factor in (1.0, 3.0) and set(scores) == {1.0, 3.0, 10.0, 0.0} and model.n_votes == 17
    factor, model, scores = weighting.choose(votes_gp(shared, shared[:6], 1))  # 6: left out, unscored
    assert (factor, scores, model.n_votes) == (0.0, {}, 6)
    never = PriorWeighting(12, (1.0, 3.0, 10.0, 0.0)).choose(votes_gp(shared, shared[:6] + pairs(10, 1), 1))
    assert never[0] in (1.0, 3.0)  # drop_after 0: kept as long as they predict today's votes
    with pytest.raises(ValueError, match="drop_after must be >= 0"):
        PriorWeighting(12, (1.0,), drop_after=-1)
    early = PriorWeighting(12, (1.0, 0.0), min_votes=5, drop_after=2)  # dropping comes before min_votes
    assert early.choose(votes_gp(shared, shared[:1], 1))[0] == 1.0
    assert early.choose(votes_gp(shared, shared[:2], 1))[:1] == (0.0,)
    prior = VotePrior([(a, b, truthful(a, b), 2.0) for a, b in shared], IDEAL)
    opt = PbBO(B, seed=0, prior=prior, n_candidates=200, prior_drop_after=3)
    factors = []
    for _ in range(4):
        a, b = opt.propose()
        opt.observe(a, b, truthful(a, b))
        factors.append(opt.prior_factor)
    assert factors[2:] == [0.0, 0.0] and opt.gp.n_votes == 4


def test_the_carried_votes_evidence_depends_on_the_prior_alone():
    shared = pairs(12, 0)
    prior_only = votes_gp(shared, [], 1)
    made = PriorWeighting.for_prior(prior_only, (1.0, 3.0, 0.0))
    assert set(made.prior_evidence) == {1.0, 3.0}  # nothing to score without them
    later = votes_gp(shared, shared[:6] + pairs(3, 5), 1)
    lazily = PriorWeighting(12, (1.0, 3.0, 0.0))
    assert made.choose(later)[2] == pytest.approx(lazily.choose(later)[2], abs=1e-9)


def test_a_first_factor_of_zero_recommends_the_start_before_any_vote():
    prior = VotePrior([(a, b, truthful(a, b), 2.0) for a, b in pairs(10, 3)], IDEAL)
    opt = PbBO(B, seed=0, prior=prior, n_candidates=200, prior_noise_factors=[0.0, 1.0])
    assert opt.prior_factor == 0.0 and opt.gp.n_votes == 0
    np.testing.assert_array_equal(opt.best(), IDEAL)

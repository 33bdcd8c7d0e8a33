"""Speed-aware sessions: the prior from earlier speeds, the early-stop rule, and the runner that uses both."""

import numpy as np
import pytest

from exo_pbbo import PbBO
from exo_pbbo.early_stop import ConfidenceStop, expected_validation_accuracy
from exo_pbbo.session.runner import SessionRunner, earlier_sessions
from exo_pbbo.session.store import SessionStore
from exo_pbbo.settings import PbBOConfig, SpeedPriorSettings
from exo_pbbo.speed_prior import EarlierSession, optimum_trend, profile_at_speed, speed_prior
from exo_pbbo.validation import true_validation_accuracy
from exo_pbbo.vote_prior import VotePrior
from exo_pbbo.wearers import SimulatedWearer, SpeedTrend
from exo_protocol.config_loader import build, to_dict
from exo_protocol.safe_bounds import SafeBounds
from tests.helpers import small_config

B = SafeBounds().array()
SPAN = B[:, 1] - B[:, 0]


def session_on(wearer, votes, seed, prior=None, **kw):
    opt = PbBO(B, seed=seed, prior=prior, n_candidates=500, **kw)
    for _ in range(votes):
        a, b = opt.propose()
        opt.observe(a, b, wearer.vote(a, b))
    return opt


def rms_share(a, b):
    return float(np.sqrt(np.mean(((np.asarray(a) - np.asarray(b)) / SPAN) ** 2)))


def test_trend_line_through_the_earlier_optima():
    x06, x10 = np.array([10.0, 4, 30, 0, 60, -8]), np.array([12.0, 5, 32, 1, 62, -10])
    s = [EarlierSession(0.6, [], x06), EarlierSession(1.0, [], x10)]
    c, slope, vm = optimum_trend(s, 1.0)
    np.testing.assert_allclose(c + slope * (1.4 - vm), 2 * x10 - x06)
    c, slope, vm = optimum_trend(s, 0.5)
    np.testing.assert_allclose(c + slope * (1.4 - vm), 0.5 * (x06 + x10) + 0.75 * (x10 - x06))  # half the slope, from the centre
    c, slope, _ = optimum_trend(s[:1], 0.5)
    np.testing.assert_allclose(slope, 0.0)
    np.testing.assert_allclose(c, x06)


def test_votes_are_transported_with_the_optimum_and_softened():
    best = np.array([12.0, 5, 37, 1, 65, -9])
    inside = (best - 0.1 * SPAN, best + 0.1 * SPAN)
    edge = (B[:, 1].copy(), best)  # moved up by the shift, it leaves the box
    s = [EarlierSession(0.6, [(*inside, 1), (*edge, -1), (*inside, 0)], best), EarlierSession(1.0, [], best + 0.1 * SPAN)]
    prior = speed_prior(s, 1.4, B, SpeedPriorSettings(noise_scale=2.0, speed_scale_mps=0.4, trend_shrink=1.0))
    shift = 0.1 * SPAN * (1.4 - 0.6) / 0.4  # the optimum moves 0.1 range per 0.4 m/s
    assert len(prior.votes) == 3  # the first, and "no preference" as two opposite votes; the edge pair dropped
    np.testing.assert_allclose(prior.votes[0][0], inside[0] + shift)
    assert [v[2] for v in prior.votes] == [1, 1, -1]
    assert prior.votes[0][3] == pytest.approx(2.0 * (1 + 0.8 / 0.4))
    np.testing.assert_allclose(prior.x_start, best + 0.1 * SPAN + 0.1 * SPAN)
    assert speed_prior([], 1.0, B, SpeedPriorSettings()) is None


def test_speed_prior_starts_a_session_near_the_earlier_optimum():
    """Speed 2 starts from speed 1's optimum, which the wearer likes at speed 2 far better than the configured start."""
    d_prior, d_centre = [], []
    for i in range(4):
        base = SimulatedWearer.random(40 + i, noise_nm=0.1)
        trend = SpeedTrend.random(np.random.default_rng(i))
        first = session_on(base.at_speed(trend, 0.6), 20, i)
        prior = speed_prior([EarlierSession(0.6, list(first.history), first.best())], 1.0, B, SpeedPriorSettings())
        opt = PbBO(B, seed=i, prior=prior, n_candidates=500)
        x0, _ = opt.propose()
        np.testing.assert_allclose(x0, first.best(), atol=0.02 * SPAN.max())  # the first proposal is the earlier optimum
        now = base.at_speed(trend, 1.0)
        d_prior.append(true_validation_accuracy(now.utility, opt.best(), B))
        d_centre.append(true_validation_accuracy(now.utility, B.mean(axis=1), B))
    assert np.mean(d_prior) > 0.9 and np.mean(d_prior) > np.mean(d_centre) + 0.1


def test_prior_votes_shape_the_model_before_any_vote_and_replay():
    base = SimulatedWearer.random(8, noise_nm=0.1)
    first = session_on(base, 15, 0)
    prior = speed_prior([EarlierSession(1.0, list(first.history), first.best())], 1.0, B, SpeedPriorSettings())
    opt = PbBO(B, seed=3, prior=prior, n_candidates=500)
    assert opt.t == 0 and opt.gp.n_votes == len(prior.votes) > 0
    winners = np.array([v[0] if v[2] == 1 else v[1] for v in prior.votes])
    losers = np.array([v[1] if v[2] == 1 else v[0] for v in prior.votes])
    assert np.mean(opt.predict(winners)[0] > opt.predict(losers)[0]) > 0.7  # the carried votes order the model already
    a, b = opt.propose()
    opt.observe(a, b, base.vote(a, b))
    again = PbBO(B, seed=3, prior=prior, n_candidates=500)
    again.observe(*opt.history[0])
    np.testing.assert_array_equal(again.propose()[0], opt.propose()[0])
    table = profile_at_speed([EarlierSession(1.0, list(first.history), first.best())], 1.2, B, SpeedPriorSettings(), n_candidates=300)
    assert table.shape == (6,) and np.all(table >= B[:, 0]) and np.all(table <= B[:, 1])


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda: EarlierSession(0.0, [], np.zeros(6)), "speed > 0"),
        (lambda: EarlierSession(1.0, [(np.zeros(6), np.ones(6), 2)], np.zeros(6)), "pref in -1/0/\\+1"),
        (lambda: EarlierSession(1.0, [], np.array([np.nan] * 6)), "finite parameter vector"),
        (lambda: VotePrior([(np.zeros(6), np.ones(6), 1, -1.0)]), "noise_scale > 0"),
        (lambda: speed_prior([], -1.0, B, SpeedPriorSettings()), "speed_mps must be > 0"),
        (lambda: optimum_trend([], 0.5), "at least one earlier session"),
        (lambda: PbBO(B, prior=VotePrior([(B[:, 1] + 1, B[:, 0], 1, 1.0)])), "prior vote x0\\[0\\] = .* outside the bounds"),
        (lambda: profile_at_speed([], 1.0, B, SpeedPriorSettings()), "at least one earlier session"),
    ],
)
def test_bad_speed_inputs_raise(make, words):
    with pytest.raises(ValueError, match=words):
        make()


class Stub:
    """Looks like a PbBO to the stop rule: a fixed posterior."""

    def __init__(self, spread, t):
        self.spread, self.t = spread, t

    def best(self):
        return B.mean(axis=1)

    def predict(self, x):
        x = np.atleast_2d(x)
        far = np.sqrt(np.mean(((x - B.mean(axis=1)) / SPAN) ** 2, axis=1))
        return -far, np.full(len(x), self.spread)


def test_early_stop_rule():
    assert expected_validation_accuracy(Stub(1e-3, 10), ConfidenceStop(B).probes) > 0.99
    assert expected_validation_accuracy(Stub(100.0, 10), ConfidenceStop(B).probes) < 0.51
    rule = ConfidenceStop(B, min_votes=4, expected_va=0.9, patience=2)
    fired = [rule.update(Stub(1e-3, t)) for t in range(1, 7)]
    assert fired == [False, False, False, True, True, True]  # confident from the start, but never before 4 votes
    rule = ConfidenceStop(B, min_votes=1, expected_va=0.9, patience=2)
    fired = [rule.update(Stub(s, t)) for t, s in enumerate([1e-3, 100.0, 1e-3, 1e-3], start=1)]
    assert fired == [False, False, False, True]  # a streak broken by doubt starts again
    with pytest.raises(ValueError, match="expected_va"):
        ConfidenceStop(B, expected_va=1.5)
    with pytest.raises(ValueError, match="min_votes, patience and n_probes"):
        ConfidenceStop(B, patience=0)


def speed_aware_config(votes=12, val=2, **stop) -> PbBOConfig:
    d = to_dict(small_config(votes, val))
    d["protocol"] |= {"speed_aware": True, "early_stop": {"when": "speed_aware"} | stop}
    return build(PbBOConfig, d)


def answer(w, c):
    return {1: "A", -1: "B", 0: "none"}[w.vote(np.array(c.a), np.array(c.b))]


def finish(runner, wearer, prefix):
    while (c := runner.current()) is not None:
        runner.record(f"{prefix}{c.idx}", c.idx, answer(wearer, c))


def test_runner_speed_aware_session_starts_from_earlier_speed_and_stops_early(tmp_path):
    w = SimulatedWearer.random(2, noise_nm=0.05)
    db = tmp_path / "s.db"
    with SessionStore(db) as store:
        first = SessionRunner.create(store, "ann", 0.6, speed_aware_config(expected_va=0.5, min_votes=3, patience=1), seed=1)
        assert first.opt.prior is None and first.current().a == speed_aware_config().initial_profile  # nothing earlier yet
        finish(first, w, "a")
        assert first.n_opt < 12  # a lenient rule stops early
        assert store.count_votes(first.session_id) == first.n_opt + 2
        SessionRunner.create(store, "bob", 0.6, speed_aware_config(), seed=1)  # another wearer's session is not used
        second = SessionRunner.create(store, "ann", 1.0, speed_aware_config(expected_va=0.5, min_votes=3, patience=1), seed=2)
        assert [s.speed_mps for s in earlier_sessions(store, second.session_id)] == [0.6]
        assert second.current().a == pytest.approx(first.best(), abs=0.03 * SPAN.max())
        for _ in range(3):
            c = second.current()
            second.record(f"b{c.idx}", c.idx, answer(w, c))
        sid, n_opt, expected = second.session_id, second.n_opt, second.current()
    with SessionStore(db) as store:  # a crash: the replay rebuilds the prior and the stop decision
        again = SessionRunner(store, sid)
        assert again.n_opt == n_opt and again.current() == expected
        later = SessionRunner.create(store, "ann", 1.4, speed_aware_config(), seed=3)
        assert [s.speed_mps for s in earlier_sessions(store, later.session_id)] == [0.6]  # the unfinished 1.0 is not used
        assert SessionRunner.create(store, "ann", 1.4, small_config(12, 2), seed=3).opt.prior is not None  # speed-aware by default
        d = to_dict(small_config(12, 2))
        d["protocol"]["speed_aware"] = False
        plain = SessionRunner.create(store, "ann", 1.4, build(PbBOConfig, d), seed=3)
        assert plain.opt.prior is None and plain.stop_rule is None  # the paper's protocol: each speed from scratch, no early stop


def test_speed_aware_settings_are_checked():
    d = to_dict(small_config())
    d["protocol"]["early_stop"] = {"when": "sometimes"}
    with pytest.raises(ValueError, match=r"protocol\.early_stop\.when: expected one of 'never', 'speed_aware', 'always'"):
        build(PbBOConfig, d)
    d["protocol"]["early_stop"] = {}
    d["protocol"]["speed_prior"] = {"trend_shrink": 2}
    with pytest.raises(ValueError, match=r"protocol\.speed_prior\.trend_shrink: expected a value <= 1"):
        build(PbBOConfig, d)

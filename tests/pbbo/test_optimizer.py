import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from exo_bench.pbbo import toy_run
from exo_pbbo import PbBO, RandomSearch
from exo_pbbo.settings import load_pbbo_config
from exo_pbbo.validation import ValidationPair, true_validation_accuracy, validation_accuracy, validation_pairs
from exo_pbbo.wearers import KINDS, SimulatedWearer
from exo_protocol.safe_bounds import SafeBounds

B = SafeBounds().array()


def run(opt, wearer, n):
    for _ in range(n):
        a, b = opt.propose()
        opt.observe(a, b, wearer.vote(a, b))
    return opt


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), votes=st.lists(st.sampled_from([-1, 0, 1]), min_size=1, max_size=6), adaptive=st.booleans())
def test_proposals_never_leave_bounds_and_differ(seed, votes, adaptive):
    opt = PbBO(B, seed=seed, n_candidates=200, adaptive_sampling=adaptive)
    for v in votes:
        a, b = opt.propose()
        for x in (a, b):
            assert np.all(x >= B[:, 0]) and np.all(x <= B[:, 1])
        assert not np.array_equal(a, b)
        opt.observe(a, b, v)
    assert np.all(opt.best() >= B[:, 0]) and np.all(opt.best() <= B[:, 1])


def test_first_pair_starts_from_initial_profile():
    cfg = load_pbbo_config()
    opt = PbBO.from_config(cfg, seed=3)
    a, b = opt.propose()
    np.testing.assert_array_equal(a, cfg.initial_profile)
    assert not np.array_equal(a, b)


def test_same_seed_same_proposals_and_propose_is_idempotent():
    w = SimulatedWearer.random(5)
    o1 = run(PbBO(B, seed=11), SimulatedWearer.random(5), 6)
    o2 = run(PbBO(B, seed=11), SimulatedWearer.random(5), 6)
    p1, p2 = o1.propose(), o2.propose()
    np.testing.assert_array_equal(p1[0], p2[0])
    np.testing.assert_array_equal(p1[1], p1[1])
    again = o1.propose()  # calling propose twice gives the same pair
    np.testing.assert_array_equal(p1[0], again[0])
    other = run(PbBO(B, seed=12), w, 6).propose()
    assert not np.array_equal(p1[0], other[0])


def test_replaying_votes_rebuilds_same_model():
    opt = run(PbBO(B, seed=2), SimulatedWearer.random(8), 8)
    replay = PbBO(B, seed=2)
    for a, b, p in opt.history:
        replay.observe(a, b, p)
    np.testing.assert_allclose(replay.gp.fit().mu, opt.gp.fit().mu)
    np.testing.assert_array_equal(replay.propose()[0], opt.propose()[0])
    np.testing.assert_array_equal(replay.best(), opt.best())


def test_no_preference_is_two_opposite_votes():
    opt = PbBO(B, seed=0)
    a, b = opt.propose()
    opt.observe(a, b, 0)
    assert opt.gp.n_votes == 2 and opt.t == 1
    mean, _ = opt.predict(np.vstack([a, b]))
    assert mean[0] == pytest.approx(mean[1], abs=1e-9)


@pytest.mark.parametrize(
    "args, words",
    [
        ((None, None, 2), "pref must be"),
        ((None, None, 0.5), "pref must be"),
        ((None, None, True), "pref must be"),
        (("short", None, 1), "shape"),
        (("nan", None, 1), "finite"),
        (("out", None, 1), "outside the bounds"),
        (("same", None, 1), "same point"),
    ],
)
def test_bad_observe_raises_and_changes_nothing(args, words):
    opt = PbBO(B, seed=0)
    a, b = opt.propose()
    x0 = {"short": a[:3], "nan": np.full(6, np.nan), "out": a + 100, "same": b, None: a}[args[0]]
    with pytest.raises(ValueError, match=words):
        opt.observe(x0, b, args[2])
    assert opt.t == 0 and opt.gp.n_votes == 0


@pytest.mark.parametrize("seed", [-1, 2**63, 1.5, True, "3", None])
def test_a_seed_that_is_not_a_non_negative_integer_is_refused_at_construction(seed):
    from exo_pbbo.early_stop import ConfidenceStop

    for make in (lambda: PbBO(B, seed=seed), lambda: RandomSearch(B, seed=seed), lambda: ConfidenceStop(B, seed=seed)):
        with pytest.raises(ValueError, match="seed must be a non-negative integer"):
            make()
    assert PbBO(B, seed=np.int64(3)).seed == 3
    assert len(PbBO(B, seed=2**63 - 1).propose()) == 2  # the largest seed still draws


@pytest.mark.parametrize("bounds", [np.zeros((0, 2)), np.array([[1.0, 0.0]]), np.array([1.0, 2.0]), np.array([[0, np.inf]])])
def test_bad_bounds(bounds):
    with pytest.raises(ValueError, match="bounds"):
        PbBO(bounds)


def test_unknown_hyperparameter():
    with pytest.raises(ValueError, match=r"PbBO\.thetta: unknown key \(known keys: .*theta"):
        PbBO(B, thetta=1)


@pytest.mark.parametrize(
    ("kwargs", "why"),
    [
        ({"theta": 0}, r"PbBO\.theta: expected a value > 0"),
        ({"gamma": 1.5}, r"PbBO\.gamma: expected a value <= 1"),
        ({"f_s": -0.1}, r"PbBO\.f_s: expected a value >= 0"),
        ({"n_candidates": 1}, r"PbBO\.n_candidates: expected a value >= 2"),
        ({"n_candidates": 20.5}, r"PbBO\.n_candidates: expected an integer"),
        ({"kernel": "matern"}, r"PbBO\.kernel: expected one of 'anchored', 'rbf'"),
        ({"sigma_n": float("nan")}, r"PbBO\.sigma_n: expected a finite number"),
        ({"adaptive_sampling": 1}, r"PbBO\.adaptive_sampling: expected true or false"),
        ({"adaptive_from_votes": -1}, r"PbBO\.adaptive_from_votes: expected a value >= 0"),
        ({"adaptive_from_votes": 2.5}, r"PbBO\.adaptive_from_votes: expected an integer"),
    ],
)
def test_hyperparameters_are_checked_by_the_settings_rules(kwargs, why):
    with pytest.raises(ValueError, match=why):
        PbBO(B, **kwargs)


def test_numpy_scalars_are_accepted_as_hyperparameters():
    assert PbBO(B, theta=np.float64(2.0), n_candidates=np.int64(50)).settings["n_candidates"] == 50


def test_pbbo_learns_a_wearer_much_better_than_random():
    vas = {"pbbo": [], "random": []}
    for i in range(4):
        for name, opt in (("pbbo", PbBO(B, seed=i)), ("random", RandomSearch(B, seed=i))):
            w = SimulatedWearer.random(i, kind=KINDS[i % 4])
            run(opt, w, 20)
            vas[name].append(true_validation_accuracy(w.utility, opt.best(), B))
    assert np.mean(vas["pbbo"]) > 0.8
    assert np.mean(vas["pbbo"]) > np.mean(vas["random"]) + 0.1


def test_toy_example_mean_correlates_with_f():
    corr, f_best = toy_run(adaptive=True, seed=0, iterations=30)
    assert corr >= 0.7 and len(f_best) == 30


@pytest.mark.slow
def test_toy_example_the_plain_kernel_finds_the_optimum_the_anchored_one_misses():
    # f is 0 at the optimum, -9 at the start (the centre); the paper's score counts f > -5
    for seed in range(3):
        assert toy_run(True, seed, 40, kernel="rbf")[1][-1] > -1.0
    anchored = [toy_run(True, seed, 40)[1][-1] for seed in range(3)]
    assert max(anchored) < -5.0


def test_validation_protocol():
    rng = np.random.default_rng(0)
    best = np.array([15, 5, 37, 1, 65, -9.0])
    pairs = validation_pairs(best, B, 40, rng)
    assert {p.optimized_is_a for p in pairs} == {True, False}  # order is shuffled
    for p in pairs:
        np.testing.assert_array_equal(p.a if p.optimized_is_a else p.b, best)
    votes = [1 if p.optimized_is_a else -1 for p in pairs]
    assert validation_accuracy(pairs, votes) == 1.0
    assert validation_accuracy(pairs, [0] * 40) == 0.0
    assert validation_accuracy([ValidationPair(best, best, False)], [-1]) == 1.0
    with pytest.raises(ValueError):
        validation_accuracy(pairs, votes[:3])


@pytest.mark.parametrize("kind", KINDS)
def test_wearers_prefer_their_ideal_and_answer_no_preference_below_jnd(kind):
    w = SimulatedWearer.random(3, kind=kind, noise_nm=0.0, lapse=0.0)
    far = np.array([4, 9, 47, 4.5, 84, -4.5])
    assert w.vote(w.ideal, far) == 1 and w.vote(far, w.ideal) == -1
    assert w.vote(w.ideal, w.ideal) == 0
    assert true_validation_accuracy(w.utility, w.ideal, B) > 0.99


def test_one_lucky_vote_does_not_move_the_robust_recommendation():
    """A mediocre profile that beats the incumbent once tops the posterior mean; 'robust' waits for a second vote."""
    picked = {"robust": 0, "mean": 0}
    for i in range(4):
        w = SimulatedWearer.random(300 + i, noise_nm=0.05)
        for rule in picked:
            opt = run(PbBO(B, seed=i, n_candidates=500, recommend=rule), SimulatedWearer.random(300 + i, noise_nm=0.05), 12)
            cand = np.random.default_rng(i).uniform(B[:, 0], B[:, 1], (200, 6))
            lucky = cand[np.argsort(w.utility(cand))[50]]  # a quarter of random profiles are worse
            opt.observe(lucky, opt.best(), 1)
            picked[rule] += int(np.array_equal(opt.best(), lucky))
    assert picked["robust"] == 0 and picked["mean"] >= 3


def test_recommendation_rules():
    opt = run(PbBO(B, seed=1, n_candidates=300), SimulatedWearer.random(1), 5)
    for rule in ("robust", "mean", "lcb", "last"):
        opt.settings["recommend"] = rule
        x = opt.best()
        assert x.shape == (6,) and np.all(x >= B[:, 0]) and np.all(x <= B[:, 1])
    opt.settings["recommend"] = "last"
    np.testing.assert_array_equal(opt.best(), opt.history[-1][0])  # Algorithm 2: the last x_{t,0}
    assert PbBO.paper(B).settings["recommend"] == "last" and PbBO.paper(B).settings["hyperparameters"] == "fixed"


def test_adaptive_from_votes_proposes_what_no_w_proposes_until_then_and_recommends_from_omega():
    w = SimulatedWearer.random(21)
    switch = PbBO(B, seed=4, n_candidates=300, adaptive_from_votes=4)
    no_w = PbBO(B, seed=4, n_candidates=300, adaptive_sampling=False)
    paper = PbBO(B, seed=4, n_candidates=300, adaptive_from_votes=0)
    for t in range(6):
        a, b = switch.propose()
        assert switch.proposes_uniform() == (t < 4)
        if t < 4:  # the same votes so far: No-W's pair exactly
            na, nb = no_w.propose()
            np.testing.assert_array_equal(a, na)
            np.testing.assert_array_equal(b, nb)
        p = w.vote(a, b)
        for opt in (switch, no_w, paper):
            opt.observe(a, b, p)
    # the recommendation's pool has omega_t's candidates throughout (No-W's has not)
    assert len(switch.recommendation_pool()) == len(paper.recommendation_pool()) > len(no_w.recommendation_pool())
    # from vote 4 on the proposal is adaptive PbBO's, given the same votes
    np.testing.assert_array_equal(switch.propose()[0], paper.propose()[0])


def test_adaptive_from_votes_does_not_hold_back_a_session_with_carried_votes():
    from exo_pbbo.vote_prior import VotePrior

    lo, hi = B[:, 0] + 0.3 * (B[:, 1] - B[:, 0]), B[:, 0] + 0.7 * (B[:, 1] - B[:, 0])
    prior = VotePrior([(lo, hi, 1, 2.0), (lo, B.mean(axis=1), 1, 2.0)])
    opt = PbBO(B, seed=1, n_candidates=200, prior=prior, adaptive_from_votes=10)
    assert not opt.proposes_uniform()
    assert PbBO(B, seed=1, n_candidates=200, adaptive_from_votes=10).proposes_uniform()
    assert PbBO(B, seed=1, n_candidates=200, adaptive_sampling=False).proposes_uniform()


def test_the_paper_samples_adaptively_from_the_start_and_the_shipped_default_after_ten_votes():
    assert PbBO.paper(B).settings["adaptive_from_votes"] == 0
    assert load_pbbo_config().optimizer.adaptive_from_votes == 10
    assert PbBO(B).settings["adaptive_from_votes"] == 10

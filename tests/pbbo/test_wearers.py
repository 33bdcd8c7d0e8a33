"""Simulated wearers: each kind behaves as its description says; the tuning / held-out split is by kind."""

import numpy as np
import pytest

from exo_pbbo.validation import true_validation_accuracy
from exo_pbbo.wearers import HELD_OUT_KINDS, KIND_SPECS, KINDS, PHASE_GRID, TUNING_KINDS, SimulatedWearer, SpeedTrend, wearer_set
from exo_protocol.profile_curve import torque_curves
from exo_protocol.safe_bounds import SafeBounds

B = SafeBounds().array()
IDEAL = np.array([15.0, 5.0, 37.0, 1.0, 65.0, -9.0])
FAR = np.array([4, 9, 47, 4.5, 84, -4.5])


def quiet(kind, **kw):
    """A wearer of ``kind`` at IDEAL that answers without noise or lapses."""
    extra = {}
    if KIND_SPECS[kind].bimodal:
        extra["second_ideal"] = np.array([8.0, 3.0, 30.0, 0.0, 55.0, -11.0])
    if KIND_SPECS[kind].drift_share:
        extra["drift_direction"] = np.ones(6)
    return SimulatedWearer(IDEAL, kind=kind, noise_nm=0.0, lapse=0.0, **extra, **kw)


def test_split_is_by_kind_disjoint_and_broad():
    assert len(KINDS) >= 8 and set(KINDS) == set(KIND_SPECS)
    assert not set(TUNING_KINDS) & set(HELD_OUT_KINDS)
    assert set(TUNING_KINDS) | set(HELD_OUT_KINDS) == set(KINDS)
    tuning, held = wearer_set("tuning", 30), wearer_set("held-out", 30)
    assert {w.kind for w in tuning} == set(TUNING_KINDS)
    assert {w.kind for w in held} == set(HELD_OUT_KINDS)
    assert not {w.seed for w in tuning} & {w.seed for w in held}  # seeds differ too
    for w in tuning + held:  # every ideal inside the safe box
        assert np.all(w.ideal >= B[:, 0]) and np.all(w.ideal <= B[:, 1])


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_prefers_its_ideal_and_answers_no_preference_below_jnd(kind):
    w = SimulatedWearer.random(3, kind=kind, noise_nm=0.0, lapse=0.0)
    assert w.vote(w.ideal, FAR) == 1 and w.vote(FAR, w.ideal) == -1
    assert w.vote(w.ideal, w.ideal) == 0
    assert true_validation_accuracy(w.utility, w._ideals()[0], B) > 0.99
    assert w.utility(w._ideals()).max() == pytest.approx(w.best_utility)


def _curve_plus(delta_nm, phase_lo, phase_hi):
    c = torque_curves(IDEAL[None], PHASE_GRID)[0].copy()
    band = (PHASE_GRID >= phase_lo) & (PHASE_GRID <= phase_hi)
    c[band] += delta_nm
    return c


def test_norms_and_phase_weightings():
    early, push_off = _curve_plus(1.0, 5, 25), _curve_plus(1.0, 50, 70)
    rmse, pw, l1 = quiet("rmse"), quiet("phase_weighted"), quiet("l1_early")
    assert rmse.cost_of_curves(early)[0] == pytest.approx(rmse.cost_of_curves(push_off)[0], rel=0.05)
    assert pw.cost_of_curves(push_off)[0] > 1.5 * pw.cost_of_curves(early)[0]  # push-off matters more
    assert l1.cost_of_curves(early)[0] > 1.5 * l1.cost_of_curves(push_off)[0]  # early stance matters more
    narrow, broad = _curve_plus(2.0, 40, 44), _curve_plus(0.6, 0, 99)  # one bad phase vs a little everywhere
    worst = quiet("worst_phase")
    assert rmse.cost_of_curves(narrow)[0] < rmse.cost_of_curves(broad)[0]
    assert worst.cost_of_curves(narrow)[0] > worst.cost_of_curves(broad)[0]


def test_peak_and_rate_aversion_and_asymmetry():
    higher_peak = IDEAL + np.array([0, 2.0, 0, 0, 0, 0])
    lower_peak = IDEAL - np.array([0, 2.0, 0, 0, 0, 0])
    rmse, peak, asym = quiet("rmse"), quiet("peak_averse"), quiet("asymmetric")
    assert rmse.utility(higher_peak[None])[0] == pytest.approx(rmse.utility(lower_peak[None])[0], rel=1e-6)
    assert peak.utility(higher_peak[None])[0] < peak.utility(lower_peak[None])[0] - 0.5
    assert asym.utility(higher_peak[None])[0] < 2 * asym.utility(lower_peak[None])[0]  # too much costs > 2x too little
    steep = IDEAL.copy()
    steep[0] = 4.0  # the flexion peak much earlier: a steep rise and a steep fall
    rate = quiet("rate_averse")
    assert rmse.utility(steep[None])[0] > rate.utility(steep[None])[0] + 0.3


def test_two_optima_both_acceptable():
    w = quiet("bimodal")
    assert w.utility(np.vstack([IDEAL, w.second_ideal])) == pytest.approx([0.0, 0.0], abs=1e-9)
    middle = 0.5 * (IDEAL + w.second_ideal)
    assert w.utility(middle[None])[0] < -0.5


def test_inconsistent_voters_flip_more_and_indifferent_ones_say_no_preference_more():
    rng = np.random.default_rng(0)
    pairs = [(rng.uniform(B[:, 0], B[:, 1]), rng.uniform(B[:, 0], B[:, 1])) for _ in range(300)]
    a = [SimulatedWearer(IDEAL, kind=k, seed=5) for k in ("rmse", "inconsistent", "indifferent")]  # same liking
    truth = [np.sign(a[0].utility(x[None])[0] - a[0].utility(y[None])[0]) for x, y in pairs]
    votes = [[w.vote(x, y) for x, y in pairs] for w in a]
    wrong = [np.mean([v == -t for v, t in zip(vs, truth)]) for vs in votes]
    zeros = [np.mean([v == 0 for v in vs]) for vs in votes]
    assert wrong[1] > wrong[0] + 0.05
    assert zeros[2] > zeros[0] + 0.1


def test_drifting_wearer_moves_during_a_session():
    w = quiet("drifting")
    start = w.utility(IDEAL[None])[0]
    for _ in range(20):
        w.vote(IDEAL, FAR)
    assert start == pytest.approx(0.0, abs=1e-9)
    assert w.utility(IDEAL[None])[0] < -0.3  # the old ideal is no longer the best
    assert w.best_utility == pytest.approx(0.0, abs=1e-9)


def test_speed_trend_moves_the_ideal_smoothly():
    trend = SpeedTrend.random(np.random.default_rng(1))
    w = SimulatedWearer.random(2)
    ideals = [w.at_speed(trend, v).ideal for v in (0.6, 1.0, 1.4)]
    np.testing.assert_allclose(ideals[1], w.ideal)  # v_ref = 1.0
    assert ideals[2][1] > ideals[1][1] > ideals[0][1]  # flexion peak grows with speed
    assert ideals[2][5] < ideals[1][5] < ideals[0][5]  # and the extension peak
    assert w.at_speed(trend, 1.4).votes_cast == 0


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"kind": "nope"}, "wearer kind must be one of"),
        ({"kind": "bimodal"}, "needs second_ideal"),
        ({"kind": "drifting"}, "needs drift_direction"),
        ({"kind": "rmse", "lapse": 1.5}, "lapse"),
        ({"kind": "rmse", "ideal": np.zeros(3)}, "ideal must be 6 finite numbers"),
    ],
)
def test_bad_wearers_raise(kwargs, words):
    kw = {"ideal": IDEAL} | kwargs
    with pytest.raises(ValueError, match=words):
        SimulatedWearer(**kw)


def test_bad_wearer_set():
    with pytest.raises(ValueError, match="wearer set must be one of"):
        wearer_set("validation", 3)
    with pytest.raises(ValueError, match="n_wearers"):
        wearer_set("tuning", 0)

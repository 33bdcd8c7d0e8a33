"""The stopping rule as pure functions, its setting, and a session runner that stops by it."""

from __future__ import annotations

import numpy as np
import pytest

from exo_pbbo.session.runner import SessionRunner, stored_settings
from exo_pbbo.session.store import SessionStore
from exo_pbbo.settings import PbBOConfig, StoppingSettings
from exo_pbbo.stopping import (
    FixedVotes,
    Settled,
    challenger,
    curve_distance_nm,
    first_stop,
    probability_beats,
    rule_for,
    settled_decision,
    settled_for,
)
from exo_pbbo.wearers import SimulatedWearer
from exo_protocol.config_loader import build, to_dict
from tests.helpers import small_config

X = np.array([15.0, 5.0, 37.0, 1.0, 65.0, -9.0])
B = np.array([[3, 25], [0, 10], [26, 48], [-3, 5], [50, 85], [-15, -4]], dtype=float)


def moved(db1: float) -> np.ndarray:
    """X with its flexion peak ``db1`` Nm higher."""
    return X + np.array([0, db1, 0, 0, 0, 0])


def test_curve_distance_is_the_rms_of_the_torque_difference_in_nm():
    assert curve_distance_nm(X, X) == 0.0
    d = curve_distance_nm(X, moved(1.0))
    assert d == pytest.approx(curve_distance_nm(moved(1.0), X))
    assert 0.2 < d < 1.0  # a 1 Nm higher peak moves part of the cycle by up to 1 Nm
    assert curve_distance_nm(X, moved(2.0)) == pytest.approx(2 * d, rel=1e-6)  # the curve is linear in the b's


def test_settled_for_counts_the_latest_votes_within_the_jnd_of_the_last():
    d1 = curve_distance_nm(X, moved(1.0))
    recs = [moved(3.0), X, moved(0.1), moved(-0.1), X]
    assert settled_for(recs, jnd_nm=0.5 * d1) == 3  # the first is 3 Nm away, the next three within
    assert settled_for(recs, jnd_nm=10.0) == 4
    assert settled_for(recs[:1], 0.3) == 0 and settled_for([], 0.3) == 0
    assert settled_for([X, moved(0.1), moved(3.0)], 0.3) == 0  # a move resets it


def test_probability_beats_uses_the_covariance():
    assert probability_beats([1.0, 0.0], np.eye(2)) == pytest.approx(0.7602, abs=1e-4)  # Phi(1 / sqrt 2)
    assert probability_beats([1.0, 0.0], [[1.0, 0.9], [0.9, 1.0]]) > 0.98  # correlated: the difference is sure
    assert probability_beats([0.0, 1.0], np.eye(2)) < 0.5
    far, near = moved(4.0), moved(0.1)
    assert np.array_equal(challenger(X, (near, far), B), far) and np.array_equal(challenger(X, (far, near), B), far)


RULE = StoppingSettings(min_votes=5, settled_votes=3, p_beats=0.9, jnd_nm=0.3, typical_votes=10)


def test_settled_stops_once_settled_and_sure_never_before_the_minimum_and_always_at_the_maximum():
    assert settled_decision(8, 3, 0.95, RULE, 20).stop
    state = settled_decision(8, 3, 0.95, RULE, 20)
    assert state.reason == (
        "stopped after 8 comparisons: the recommendation has not moved beyond 0.3 Nm for 3 votes and beats the next candidate with p = 0.95"
    )
    one = StoppingSettings(min_votes=5, settled_votes=1, p_beats=0.9, jnd_nm=0.3, typical_votes=10)
    assert "beyond 0.3 Nm for 1 vote and beats" in settled_decision(6, 1, 0.95, one, 20).reason
    assert not settled_decision(4, 3, 0.99, RULE, 20).stop  # settled and sure, but below min_votes
    assert not settled_decision(8, 2, 0.99, RULE, 20).stop  # not settled for long enough
    assert not settled_decision(8, 5, 0.80, RULE, 20).stop  # settled, not sure
    assert not settled_decision(8, 5, None, RULE, 20).stop
    end = settled_decision(20, 0, 0.1, RULE, 20)
    assert end.stop and end.reason == "stopped after 20 comparisons: the protocol's maximum"
    assert settled_decision(6, 0, 0.1, RULE, 6).stop  # a protocol shorter than min_votes ends at its own length


def test_likely_total_is_between_now_and_the_maximum():
    assert settled_decision(0, 0, None, RULE, 20).likely_total == 10  # nothing known: the typical length
    assert settled_decision(12, 1, 0.95, RULE, 20).likely_total == 14  # two more settled votes
    assert settled_decision(19, 0, 0.2, RULE, 20).likely_total == 20
    assert settled_decision(3, 0, None, RULE, 8).likely_total == 8  # never beyond the maximum
    assert settled_decision(12, 1, 0.95, RULE, 20).text(5) == "likely done in about 14 comparisons, then 5 validation pairs"


def test_first_stop_replays_the_rule_over_a_session():
    recs = [moved(3.0 - t) if t < 3 else X for t in range(12)]  # settles from vote 4 on
    sure = [0.95] * 12
    assert first_stop(recs, sure, RULE, 20) == 7  # settled for 3 votes after vote 7 (votes 4..7 equal)
    assert first_stop(recs, [0.5] * 12, RULE, 20) == 12  # never sure: the session's length
    assert first_stop(recs, sure, RULE, 6) == 6  # the maximum wins
    early = StoppingSettings(min_votes=9, settled_votes=3, p_beats=0.9, jnd_nm=0.3)
    assert first_stop(recs, sure, early, 20) == 9


def test_fixed_votes_is_the_paper():
    rule = FixedVotes(20)
    assert not rule.state(19).stop and rule.state(19).likely_total == 20
    assert rule.state(20).stop and rule.state(20).reason == "stopped after 20 comparisons: the protocol's fixed length"
    assert isinstance(rule_for(StoppingSettings(rule="fixed"), 20), FixedVotes)
    assert isinstance(rule_for(StoppingSettings(), 20), Settled)


def config_with(**stopping) -> PbBOConfig:
    d = to_dict(small_config(14, 2))
    d["protocol"]["stopping"] = d["protocol"]["stopping"] | stopping
    return build(PbBOConfig, d)


@pytest.mark.parametrize(
    ("key", "value", "words"),
    [
        ("rule", "sometimes", "protocol.stopping.rule: expected one of 'settled', 'fixed'"),
        ("jnd_nm", -0.3, "protocol.stopping.jnd_nm: expected a value > 0"),
        ("p_beats", 1.0, "protocol.stopping.p_beats: expected a value < 1"),
        ("settled_votes", 0, "protocol.stopping.settled_votes: expected a value >= 1"),
    ],
)
def test_a_bad_stopping_setting_names_its_key(key, value, words):
    with pytest.raises(ValueError, match=words.replace(".", r"\.").replace("(", r"\(")):
        config_with(**{key: value})


def test_the_shipped_rule_is_settled_and_speed_aware_is_on():
    from exo_pbbo.settings import load_pbbo_config

    p = load_pbbo_config().protocol
    assert p.stopping.rule == "settled" and p.speed_aware and p.stopping.min_votes <= p.votes


def test_a_session_stops_when_settled_and_a_replay_stops_at_the_same_vote(tmp_path):
    w = SimulatedWearer.random(3, noise_nm=0.05)
    cfg = config_with(rule="settled", min_votes=4, settled_votes=2, jnd_nm=1.5, p_beats=0.5, typical_votes=10)
    db = tmp_path / "s.db"
    with SessionStore(db) as store:
        r = SessionRunner.create(store, "ann", 1.0, cfg, seed=1)
        assert r.stopping_text == "likely done in about 10 comparisons, then 2 validation pairs"
        while (c := r.current()) is not None and c.kind == "opt":
            r.record(f"v{c.idx}", c.idx, {1: "A", -1: "B", 0: "none"}[w.vote(np.array(c.a), np.array(c.b))])
        assert 4 <= r.n_opt < 14, r.stopping_text
        assert r.stop_state.stop and r.stopping_text.startswith(f"stopped after {r.n_opt} comparisons: the recommendation has not moved")
        sid, n_opt, text = r.session_id, r.n_opt, r.stopping_text
    with SessionStore(db) as store:
        again = SessionRunner(store, sid)
        assert (again.n_opt, again.stopping_text) == (n_opt, text)
        assert again.current() is not None and again.current().kind == "val"


def test_a_session_stored_without_the_setting_replays_with_the_fixed_count():
    d = to_dict(small_config(14, 2))
    del d["protocol"]["stopping"]
    assert stored_settings(d)["protocol"]["stopping"] == {"rule": "fixed"}

import numpy as np
import pytest

from exo_pbbo.session.runner import SessionRunner
from exo_pbbo.session.store import SessionStore
from exo_pbbo.wearers import SimulatedWearer
from tests.helpers import small_config


def answer(w, c):
    return {1: "A", -1: "B", 0: "none"}[w.vote(np.array(c.a), np.array(c.b))]


def test_session_protocol_and_resume_after_crash(tmp_path):
    db = tmp_path / "s.db"
    w = SimulatedWearer.random(1)
    with SessionStore(db) as store:
        r = SessionRunner.create(store, "alice", 1.0, small_config(), seed=4)
        sid = r.session_id
        for k in range(4):
            c = r.current()
            assert c.idx == k and c.kind == "opt"
            assert r.record(f"v{k}", k, answer(w, c)) == (True, False)
        expected_next = r.current()
    # "crash": a new process opens the store again
    with SessionStore(db) as store:
        r2 = SessionRunner(store, sid)
        assert r2.votes_stored == 4
        again = r2.current()
        assert again == expected_next
        # a repeated vote (same id) is acknowledged and not stored twice
        assert r2.record("v3", 3, "A") == (False, True)
        assert store.count_votes(sid) == 4
        with pytest.raises(ValueError, match="current comparison is 4"):
            r2.record("stale", 2, "A")
        with pytest.raises(ValueError, match="choice"):
            r2.record("bad", 4, "C")
        while (c := r2.current()) is not None:
            if c.kind == "val":
                assert c.optimized_is_a is not None
                best = r2.best()
                assert best in (c.a, c.b)
            r2.record(f"v{c.idx}", c.idx, answer(w, c))
        info = store.session(sid)
        assert info["status"] == "done" and 0.0 <= info["va"] <= 1.0 and len(info["best"]) == 6
        assert store.count_votes(sid) == 9
        with pytest.raises(ValueError, match="complete"):
            r2.record("late", 9, "A")


def test_many_wearers_and_sessions(tmp_path):
    with SessionStore(tmp_path / "s.db") as store:
        a = SessionRunner.create(store, "alice", 0.6, small_config(2, 1))
        SessionRunner.create(store, "bob", 1.0, small_config(2, 1))
        SessionRunner.create(store, "alice", 1.4, small_config(2, 1))
        assert [s["wearer"] for s in store.sessions()] == ["alice", "bob", "alice"]
        assert len(store.sessions("alice")) == 2
        assert store.latest_running("alice", 0.6) == a.session_id


def test_a_session_stored_without_a_later_setting_replays_with_the_value_it_ran_with(tmp_path):
    with SessionStore(tmp_path / "s.db") as store:
        new = SessionRunner.create(store, "alice", 1.0, small_config(), seed=1)
        assert new.opt.settings["prior_drop_after"] == 14  # today's default
        settings = store.session(new.session_id)["settings"]
        del settings["optimizer"]["prior_drop_after"]
        old_id = store.create_session("bob", 1.0, 1, settings)
        assert "prior_drop_after" not in store.session(old_id)["settings"]["optimizer"]
        assert SessionRunner(store, old_id).opt.settings["prior_drop_after"] == 0  # never, as before the key


def test_a_seed_out_of_range_stores_no_session_and_the_largest_is_kept(tmp_path):
    with SessionStore(tmp_path / "s.db") as store:
        before = store.sessions()
        for bad in (-1, 2**63):
            with pytest.raises(ValueError, match=r"seed must be a non-negative integer of at most 2\*\*63 - 1, got "):
                SessionRunner.create(store, "alice", 1.0, small_config(), seed=bad)
            with pytest.raises(ValueError, match="seed must be"):  # the store refuses it on its own too
                store.create_session("alice", 1.0, bad, {})
        assert store.sessions() == before
        sid = SessionRunner.create(store, "alice", 1.0, small_config(), seed=2**63 - 1).session_id
    with SessionStore(tmp_path / "s.db") as store:
        r = SessionRunner(store, sid)
        assert r.info["seed"] == 2**63 - 1 and r.current() is not None

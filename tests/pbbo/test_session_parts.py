"""The session service's parts that need no daemon: the speed check, the walking clock, the
clinician's controls, the prompt's and the simulated wearer's votes into a real store, and a
pause (on a real Zenoh session, no daemon on it)."""

import threading

import numpy as np
import pytest

from exo_pbbo.session.breaks import Breaks
from exo_pbbo.session.controls import Controls
from exo_pbbo.session.daemon_link import DaemonLink
from exo_pbbo.session.progress import Progress
from exo_pbbo.session.runner import SessionRunner
from exo_pbbo.session.service_settings import ServiceSettings
from exo_pbbo.session.simulated_voter import SimulatedVoter
from exo_pbbo.session.speed_check import SpeedCheck
from exo_pbbo.session.store import SessionStore
from exo_pbbo.session.vote_intake import PromptVotes, VoteIntake
from exo_pbbo.session.walking_clock import WalkingClock
from exo_pbbo.wearers import PHASE_GRID, SimulatedWearer
from exo_protocol import wire
from exo_protocol.profile_curve import torque_curves
from exo_protocol.zenoh_session import open_zenoh
from tests.helpers import small_config, wait_for


def test_three_strides_off_speed_pause_and_a_stride_in_range_or_without_an_estimate_starts_the_count_again():
    check = SpeedCheck(margin_mps=0.15, strides=3)
    assert [check.off_speed(v, 1.0) for v in (1.4, 1.4, 1.1, 1.4, 1.4, None, 1.4, 1.4)] == [None] * 8
    why = check.off_speed(1.4, 1.0)
    assert why is not None and "1.40 m/s" in why and "set the treadmill to 1.00 m/s" in why
    assert check.off_speed(1.4, 1.0) is None  # counting again from the pause
    assert check.in_range(1.1, 1.0) and check.in_range(0.9, 1.0) and not check.in_range(1.2, 1.0)
    assert not check.in_range(None, 1.0)  # back only on an estimate


def test_the_walking_clock_counts_polls_at_most_a_second_apart_and_not_across_a_pause():
    clock = WalkingClock()
    for t in (10.0, 10.5, 11.0, 14.0):  # 14.0: three seconds between two trials count as one
        clock.poll(t)
    assert clock.walked_s == pytest.approx(2.0)
    clock.restart()
    clock.poll(100.0)
    clock.poll(100.25)
    assert clock.walked_s == pytest.approx(2.25)
    clock.reset()
    clock.poll(200.0)
    assert clock.walked_s == 0.0


def test_controls_come_in_order_and_a_malformed_one_is_refused():
    controls = Controls()
    assert controls.take() is None and controls.take(0.01) is None
    assert wire.decode(controls.on_query(wire.encode(wire.SessionControl(op="try", option="B")))).ok
    controls.put(wire.SessionControl(op="next"))
    assert controls.take() == wire.SessionControl(op="try", option="B")
    assert controls.take(0.01) == wire.SessionControl(op="next")
    with pytest.raises(ValueError):
        controls.on_query(b"not a control")


@pytest.fixture
def session(tmp_path):
    with SessionStore(tmp_path / "s.db") as store:
        runner = SessionRunner.create(store, "alice", 1.0, small_config(2, 1), seed=2)
        states: list[wire.SessionState] = []
        progress = Progress(ServiceSettings(), WalkingClock(), lambda: runner, states.append)
        yield runner, progress, VoteIntake(lambda: runner, progress)


def test_the_prompt_walks_an_option_again_when_asked_then_its_vote_is_stored(session):
    runner, progress, intake = session
    answers, walked = iter(["tryB", "maybe", "B"]), []
    cur = runner.current()
    PromptVotes(lambda c: next(answers), intake).collect(cur, {}, walked.append)
    assert walked == ["B"]
    assert runner.votes_stored == 1 and runner.store.votes(runner.session_id)[0].pref == -1
    progress.trial_applied()
    assert len(progress.timings) == 1  # vote stored -> next trial applied


def test_the_simulated_wearer_votes_for_the_torque_it_felt_closer_to_its_ideal(session):
    runner, _, intake = session
    wearer = SimulatedWearer.random(5, noise_nm=0.0, lapse=0.0)
    far = np.array([4, 9, 47, 4.5, 84, -4.5])
    ideal, other = torque_curves(np.vstack([wearer.ideal, far]), PHASE_GRID)
    SimulatedVoter(wearer, intake).collect(runner.current(), {"A": other, "B": ideal}, lambda option: None)
    assert runner.store.votes(runner.session_id)[0].pref == -1  # B felt as it likes


def test_a_try_asked_while_paused_waits_and_is_served_once_resumed(session):
    runner, progress, _ = session
    z = open_zenoh("peer", ["tcp/127.0.0.1:0"], [], False)
    try:
        link = DaemonLink(z, wire.keys("exo1"), 1.0)
        controls, stop, clock = Controls(), threading.Event(), WalkingClock()
        breaks = Breaks(ServiceSettings(), lambda: link, lambda: runner, progress, clock, SpeedCheck(0.15, 3), controls, stop)
        controls.put(wire.SessionControl(op="try", option="A"))
        paused = threading.Thread(target=breaks.pause, args=("the treadmill", "table", "speed"))
        paused.start()
        wait_for(lambda: progress.phase == "paused", 10, "the pause")
        controls.put(wire.SessionControl(op="resume"))
        paused.join(10)
        assert not paused.is_alive() and progress.message.startswith("resumed")
        assert controls.take() == wire.SessionControl(op="try", option="A") and controls.take() is None
    finally:
        stop.set()
        z.close()

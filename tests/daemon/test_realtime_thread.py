"""Real-time thread settings: applied for the span of a run, then undone; failures are skipped, not raised."""

import os
import struct
import threading

import pytest

from exo_daemon.assembly import build_daemon
from exo_daemon.control.realtime_thread import RealtimeThread
from exo_daemon.control.table_file import load_profile_table
from exo_daemon.settings import ExoConfig, load_exo_config
from exo_daemon.simulation.backend import SimulatedMotors
from exo_daemon.simulation.walker import Treadmill
from exo_protocol.config_loader import build, to_dict


def in_thread(fn):
    """Run ``fn`` in a fresh thread (settings are per thread: never leak into pytest's) and return its result."""
    out = {}

    def run():
        try:
            out["value"] = fn()
        except BaseException as err:  # re-raised in the caller
            out["error"] = err

    th = threading.Thread(target=run)
    th.start()
    th.join()
    if "error" in out:
        raise out["error"]
    return out["value"]


def test_latency_request_is_written_and_held_until_close(tmp_path):
    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(b"")

    def run():
        rt = RealtimeThread(cpu_latency_us=7, latency_device=str(dev))
        fd = rt._latency_fd
        held = os.fstat(fd).st_size
        rt.close()
        with pytest.raises(OSError):
            os.fstat(fd)  # closed: the kernel drops the request
        return rt.applied, held

    applied, held = in_thread(run)
    assert applied == {"cpu_latency_us": 7} and held == 4
    assert dev.read_bytes() == struct.pack("i", 7)


def test_missing_latency_device_is_skipped_with_a_warning(tmp_path, caplog):
    rt = in_thread(lambda: RealtimeThread(cpu_latency_us=0, latency_device=str(tmp_path / "absent")))
    assert "cpu_latency_us" not in rt.applied
    assert "cannot request 0 us CPU latency" in caplog.text


def test_affinity_is_applied_then_restored():
    def run():
        before = os.sched_getaffinity(0)
        with RealtimeThread(cpus=[0]) as rt:
            inside = os.sched_getaffinity(0)
        return before, inside, os.sched_getaffinity(0), rt.applied

    before, inside, after, applied = in_thread(run)
    assert inside == {0} and after == before and applied == {"cpus": [0]}


def test_fifo_is_applied_then_restored_or_skipped_without_permission():
    def run():
        with RealtimeThread(priority=10) as rt:
            inside = os.sched_getscheduler(0)
        return inside, os.sched_getscheduler(0), rt.applied

    inside, after, applied = in_thread(run)
    assert after == os.SCHED_OTHER
    if "sched_fifo" in applied:
        assert inside == os.SCHED_FIFO and applied["sched_fifo"] == 10
    else:  # not permitted here: the thread carries on at normal priority
        assert inside == os.SCHED_OTHER


@pytest.mark.parametrize("kwargs", [{"priority": 100}, {"priority": -1}, {"cpu_latency_us": -5}])
def test_bad_settings_are_refused(kwargs):
    with pytest.raises(ValueError):
        RealtimeThread(**kwargs)


class _SeesThread:
    """Observer recording the control thread's policy and affinity while the loop runs."""

    def __init__(self):
        self.seen = set()

    def offer(self, sample):
        self.seen.add((os.sched_getscheduler(0), frozenset(os.sched_getaffinity(0))))


def _cfg(**control):
    d = to_dict(load_exo_config())
    d["control"].update(control)
    return build(ExoConfig, d)


def test_loop_applies_the_settings_only_on_the_real_clock():
    cfg = _cfg(realtime_priority=10, cpu_affinity=[0], cpu_latency_us=None)
    table = load_profile_table()

    def run(realtime):
        obs = _SeesThread()
        with build_daemon(cfg, table, SimulatedMotors(cfg, Treadmill(1.0), realtime=realtime), observers=[obs]) as dm:
            dm.loop.supervisor.request_assist()
            dm.loop.run(0.5)
        return obs.seen, os.sched_getscheduler(0), os.sched_getaffinity(0)

    before = in_thread(lambda: os.sched_getaffinity(0))
    seen_sim, _, _ = in_thread(lambda: run(False))
    assert seen_sim == {(os.SCHED_OTHER, frozenset(before))}  # simulated time: nothing touched
    seen_rt, policy_after, cpus_after = in_thread(lambda: run(True))
    policies = {p for p, _ in seen_rt}
    assert {c for _, c in seen_rt} == {frozenset({0})}
    assert policies in ({os.SCHED_FIFO}, {os.SCHED_OTHER})  # FIFO where permitted
    assert policy_after == os.SCHED_OTHER and cpus_after == before  # undone when the run ends

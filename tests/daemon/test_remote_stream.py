"""The remote stream: the plots' columns at 25 samples/s of daemon time, rounded, within its budget."""

import threading

import pytest
import zenoh

from exo_daemon.network.remote_stream import REMOTE_COLUMNS, RemoteStream
from exo_protocol import wire
from exo_protocol.zenoh_session import make_config
from tests.helpers import wait_for

N = len(wire.TELEMETRY_COLUMNS)
T = wire.TELEMETRY_COLUMNS.index("t")


def rows(t0: float, n: int, dt: float = 0.005) -> list[list[float | None]]:
    """``n`` full telemetry rows from ``t0`` s every ``dt`` s, every other value 1.23456789."""
    out = []
    for i in range(n):
        r: list[float | None] = [1.23456789] * N
        r[T] = t0 + i * dt
        out.append(r)
    return out


def test_one_sample_per_period_of_daemon_time_however_the_rows_are_batched():
    whole, pieces = RemoteStream(25.0), RemoteStream(25.0)
    data = rows(10.0, 2000)  # 10 s at 200 samples/s
    whole.offer(data)
    for i in range(0, len(data), 7):
        pieces.offer(data[i : i + 7])
    a, b = whole.take(), pieces.take()
    assert a == b and len(a) == 250
    ts = [r[0] for r in a]
    assert all(abs((y - x) - 0.04) < 1e-6 for x, y in zip(ts, ts[1:]))
    assert whole.take() == []  # taken once


def test_columns_are_the_plots_and_values_are_rounded_to_what_a_plot_shows():
    s = RemoteStream(25.0)
    s.offer(rows(0.0, 1))
    (r,) = s.take()
    assert s.columns == REMOTE_COLUMNS and len(r) == len(REMOTE_COLUMNS)
    got = dict(zip(REMOTE_COLUMNS, r))
    assert got["q_l"] == 1.235 and got["phase"] == 1.2 and got["speed"] == 1.23 and got["tau_d_l"] == 1.23


def test_a_gap_or_a_clock_going_back_starts_afresh_and_none_stays_none():
    s = RemoteStream(25.0)
    s.offer(rows(0.0, 10))  # 0 .. 0.045 s: two samples
    s.offer(rows(5.0, 1))  # a pause
    s.offer(rows(1.0, 1))  # the clock went back (a restarted simulation)
    missing = rows(2.0, 1)
    missing[0][wire.TELEMETRY_COLUMNS.index("tau_hat_l")] = None
    s.offer(missing)
    got = [r[0] for r in s.take()]
    assert got == [0.0, 0.04, 5.0, 1.0, 2.0]
    s.offer([[None] * N])  # no time: not a sample
    assert s.take() == []


@pytest.mark.parametrize(
    ("rate", "columns", "why"),
    [(0.0, REMOTE_COLUMNS, "rate_hz must be > 0"), (25.0, ["phase"], "must include 't'"), (25.0, ["t", "nope"], "nope")],
)
def test_bad_settings_are_refused(rate, columns, why):
    with pytest.raises(ValueError, match=why):
        RemoteStream(rate, columns)


def test_the_daemon_publishes_the_remote_stream_within_its_budget(daemon, endpoint):
    """On the wire: REMOTE_COLUMNS, one sample per 40 ms of daemon time, at most 8 KiB per daemon second."""
    k = wire.keys(daemon.cfg.device_id)
    got: list[tuple[wire.Telemetry, int]] = []
    lock = threading.Lock()

    def on(sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        with lock:
            got.append((wire.decode_as(payload, wire.Telemetry), len(payload)))

    with zenoh.open(make_config(listen=[], connect=[endpoint])) as z:
        sub = z.declare_subscriber(k.remote_telemetry, on)
        wait_for(lambda: sum(len(m.rows) for m, _ in got) >= 100, 60.0, "100 samples on the remote stream")
        sub.undeclare()
    with lock:
        msgs = list(got)
    assert all(m.columns == REMOTE_COLUMNS for m, _ in msgs)
    ts = [r[0] for m, _ in msgs for r in m.rows]
    steps = [b - a for a, b in zip(ts, ts[1:])]
    assert steps and min(steps) > 0.03 and 0.0395 < sorted(steps)[len(steps) // 2] < 0.0405  # on a 40 ms grid, none twice
    span = ts[-1] - ts[0]
    assert sum(n for _, n in msgs[1:]) / span <= 8 * 1024, "bytes per second of daemon time"

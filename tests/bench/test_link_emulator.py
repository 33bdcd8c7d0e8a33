"""The link emulator shapes what it forwards: delay, rate, outages; bad shapes are refused."""

import socket
import threading
import time

import pytest

from exo_bench.link_emulator import Link, LinkEmulator, LinkShape


class Echo:
    """A TCP echo server on loopback (the emulator's upstream)."""

    def __init__(self) -> None:
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            threading.Thread(target=self._echo, args=(conn,), daemon=True).start()

    @staticmethod
    def _echo(conn: socket.socket) -> None:
        with conn:
            while data := conn.recv(65536):
                conn.sendall(data)

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def echo():
    e = Echo()
    yield e
    e.close()


def recv_exactly(s: socket.socket, n: int) -> bytes:
    out = b""
    while len(out) < n:
        chunk = s.recv(n - len(out))
        assert chunk, "the link closed"
        out += chunk
    return out


def test_a_round_trip_takes_at_least_the_links_delay_both_ways(echo):
    with LinkEmulator(Link.symmetric_rtt(0.2, None, None), ("127.0.0.1", echo.port)) as link:
        with socket.create_connection(("127.0.0.1", link.port), timeout=30) as s:
            t0 = time.monotonic()
            s.sendall(b"ping")
            assert recv_exactly(s, 4) == b"ping"
            assert time.monotonic() - t0 >= 0.2
        assert link.bytes_up == 4 and link.bytes_down == 4


def test_the_rate_caps_what_gets_through_and_the_bytes_arrive_whole_in_order(echo):
    data = bytes(range(256)) * 128  # 32 KiB: 1 s at 256 kbit/s
    with LinkEmulator(Link(LinkShape(rate_bps=256e3), LinkShape()), ("127.0.0.1", echo.port)) as link:
        with socket.create_connection(("127.0.0.1", link.port), timeout=30) as s:
            t0 = time.monotonic()
            s.sendall(data)
            assert recv_exactly(s, len(data)) == data
            assert time.monotonic() - t0 >= 0.95 * len(data) * 8 / 256e3


def test_a_cut_holds_every_byte_until_the_link_is_back(echo):
    with LinkEmulator(Link.symmetric_rtt(0.0, None, None), ("127.0.0.1", echo.port)) as link:
        with socket.create_connection(("127.0.0.1", link.port), timeout=30) as s:
            s.sendall(b"a")
            assert recv_exactly(s, 1) == b"a"
            link.cut()
            assert link.is_cut
            s.sendall(b"held")
            s.settimeout(1.0)
            with pytest.raises(TimeoutError):
                s.recv(4)
            link.restore()
            s.settimeout(30)
            assert recv_exactly(s, 4) == b"held"


@pytest.mark.parametrize(
    ("kw", "why"),
    [
        ({"delay_s": -0.1}, "delay_s"),
        ({"jitter_s": 11.0}, "jitter_s"),
        ({"rate_bps": 0.0}, "rate_bps"),
        ({"loss": 1.0}, "loss"),
        ({"queue_bytes": 100}, "queue_bytes"),
    ],
)
def test_a_bad_shape_names_what_is_wrong(kw, why):
    with pytest.raises(ValueError, match=why):
        LinkShape(**kw)

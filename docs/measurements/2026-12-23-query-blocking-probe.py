"""Does a busy queryable callback hold up another query on the same Zenoh link?

Two sessions on loopback; the first serves ``t/busy`` (keeps the CPU busy for 2 s in pure
Python, then replies) and ``t/fast`` (replies at once). The second asks ``t/busy`` from a
thread, and 0.1 s later ``t/fast``: the time ``t/fast`` took is printed.

    .venv/bin/python docs/measurements/2026-12-23-query-blocking-probe.py
"""

import socket
import threading
import time

import zenoh


def _config(key: str, endpoint: str) -> zenoh.Config:
    c = zenoh.Config()
    c.insert_json5(key, f'["{endpoint}"]')
    c.insert_json5("scouting/multicast/enabled", "false")
    return c


def main() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    server = zenoh.open(_config("listen/endpoints", endpoint))
    asker = zenoh.open(_config("connect/endpoints", endpoint))

    def busy(q: zenoh.Query) -> None:
        t = time.monotonic()
        while time.monotonic() - t < 2.0:
            sum(range(1000))
        q.reply(q.key_expr, b"busy done")
        q.drop()

    def fast(q: zenoh.Query) -> None:
        q.reply(q.key_expr, b"fast")
        q.drop()

    decl = [server.declare_queryable("t/busy", busy), server.declare_queryable("t/fast", fast)]
    time.sleep(0.5)
    slow = threading.Thread(target=lambda: list(asker.get("t/busy", timeout=5)))
    slow.start()
    time.sleep(0.1)
    t1 = time.monotonic()
    got = [r.ok.payload.to_bytes() for r in asker.get("t/fast", timeout=5) if r.ok]
    took = time.monotonic() - t1
    slow.join()
    print(f"t/fast answered {got} in {1e3 * took:.1f} ms while t/busy kept its callback busy for 2 s")
    for d in decl:
        d.undeclare()
    asker.close()
    server.close()


if __name__ == "__main__":
    main()

"""Which stream a panel reads: full near the exo, remote across the internet, or as asked."""

import pytest

from exo_panel.stream import choose_stream, endpoint_host, is_near


@pytest.mark.parametrize(
    ("connect", "stream"),
    [
        (["tcp/127.0.0.1:7447"], "full"),
        (["tcp/192.168.1.20:7447", "tcp/10.0.0.5:7447"], "full"),
        (["tls/[fd00::1]:7447"], "full"),
        (["tcp/exo1.local:7447"], "full"),
        (["unixsock-stream//tmp/zenoh.sock"], "full"),
        (["tls/93.184.215.14:7447"], "remote"),
        (["tls/router.example.org:7447"], "remote"),
        (["tcp/127.0.0.1:7447", "tls/router.example.org:7447"], "remote"),  # any far endpoint
        (["tls/203.0.113.7:7447"], "remote"),  # documentation and benchmarking ranges stand for the internet
        (["tls/198.18.0.9:7447"], "remote"),
        (["tls/[2001:db8::7]:7447"], "remote"),
        (["tls/100.64.0.1:7447"], "remote"),  # a mobile carrier's shared address space
        (["tcp/[::ffff:192.168.1.20]:7447"], "full"),
        (["tcp/[::ffff:8.8.8.8]:7447"], "remote"),
    ],
)
def test_auto_is_full_near_the_exo_and_remote_far_from_it(connect, stream):
    assert choose_stream("auto", connect) == stream


def test_asked_for_is_what_it_gets_and_a_bad_choice_is_refused():
    assert choose_stream("remote", ["tcp/127.0.0.1:7447"]) == "remote"
    assert choose_stream("full", ["tls/router.example.org:7447"]) == "full"
    with pytest.raises(ValueError, match="auto, full, remote"):
        choose_stream("fast", [])


def test_hosts():
    assert endpoint_host("tls/[2001:db8::1]:7447?iface=eth0") == "2001:db8::1"
    assert endpoint_host("tcp/localhost:7447") == "localhost" and is_near("localhost")
    assert not is_near("8.8.8.8") and is_near("169.254.3.4")

"""The sample router config: mutual TLS, user/password and an ACL that lets only the laptop command the exo."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from exo_protocol import wire
from exo_protocol.zenoh_session import make_config
from tests.helpers import EXO, free_port, needs

ROOT = Path(__file__).resolve().parents[2]

pytestmark = [needs("openssl"), pytest.mark.xdist_group("router_acl")]  # one worker makes the certificates once


def make_certs(d: Path) -> None:
    def run(*args):
        subprocess.run(["openssl", *args], cwd=d, check=True, capture_output=True)

    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca-key.pem", "-out", "ca.pem", "-days", "2",
        "-subj", "/CN=exo-test-ca")  # fmt: skip
    for n in ("router", "exo1", "exo2", "laptop", "observer", "far-observer"):
        run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{n}-key.pem", "-out", f"{n}.csr", "-subj", f"/CN={n}")
        (d / f"{n}.ext").write_text(
            "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
            "keyUsage=digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth,clientAuth\n"
        )
        run("x509", "-req", "-in", f"{n}.csr", "-CA", "ca.pem", "-CAkey", "ca-key.pem", "-CAcreateserial", "-out", f"{n}.pem", "-days", "2",
            "-extfile", f"{n}.ext")  # fmt: skip


@pytest.fixture(scope="module")
def router(tmp_path_factory):
    d = tmp_path_factory.mktemp("tls")
    make_certs(d)
    (d / "cred.txt").write_text("exo1:pw-exo\nlaptop:pw-laptop\nobserver:pw-obs\nfar-observer:pw-far\n")
    port = free_port()
    conf = zenoh.Config.from_file(str(ROOT / "config" / "zenoh-router.json5"))
    conf.insert_json5("listen/endpoints", json.dumps([f"tls/localhost:{port}"]))
    for key, name in (("root_ca_certificate", "ca.pem"), ("listen_certificate", "router.pem"), ("listen_private_key", "router-key.pem")):
        conf.insert_json5(f"transport/link/tls/{key}", json.dumps(str(d / name)))
    conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(d / "cred.txt")))
    session = zenoh.open(conf)
    yield d, port
    session.close()


CLIENT_EXAMPLE = ROOT / "docs" / "examples" / "zenoh-client.json5"


def client(d: Path, port: int, user: str, password: str, cert: str | None = None) -> zenoh.Session:
    """A client with ``cert``'s certificate (default: ``user``'s) and ``user``'s credentials,
    from the README's example client file with its values filled in, as a user would."""
    cert = cert or user
    text = CLIENT_EXAMPLE.read_text()
    for old, new in (("/etc/exo-pbbo/tls/ca.pem", d / "ca.pem"), ("/etc/exo-pbbo/tls/exo1.pem", d / f"{cert}.pem"),
                     ("/etc/exo-pbbo/tls/exo1-key.pem", d / f"{cert}-key.pem"), ('user: "exo1"', f"user: {json.dumps(user)}"),
                     ('password: "change-me"', f"password: {json.dumps(password)}")):  # fmt: skip
        assert str(old) in text, f"{CLIENT_EXAMPLE.name} no longer has {old}"
        text = text.replace(str(old), str(new))
    filled = d / f"client-{user}-{cert}-{abs(hash(password))}.json5"
    filled.write_text(text)
    return zenoh.open(make_config("client", [], [f"tls/localhost:{port}"], False, 3000, str(filled)))


@pytest.mark.slow
def test_only_the_laptop_commands_everyone_observes(router):
    d, port = router
    k = wire.keys("exo1")
    exo = client(d, port, "exo1", "pw-exo")
    laptop = client(d, port, "laptop", "pw-laptop")
    observer = client(d, port, "observer", "pw-obs")
    try:
        q = exo.declare_queryable(k.estop, lambda q: q.reply(q.key_expr, wire.ok_reply()))
        pubs = [exo.declare_publisher(k.telemetry), exo.declare_publisher(k.remote_telemetry)]
        seen: dict[str, list] = {k.telemetry: [], k.remote_telemetry: []}
        subs = [observer.declare_subscriber(key, lambda s, key=key: seen[key].append(s)) for key in seen]
        deadline = time.monotonic() + 30  # put until the routes exist (slow to form on a loaded machine)
        while not all(seen.values()) and time.monotonic() < deadline:
            for pub in pubs:
                pub.put(b"sample")
            time.sleep(0.1)
        assert seen[k.telemetry], "an observer receives telemetry"
        assert seen[k.remote_telemetry], "and the remote stream"
        assert [r.ok is not None for r in laptop.get(k.estop, timeout=3)] == [True], "the laptop may e-stop"
        assert not [r for r in observer.get(k.estop, timeout=2) if r.ok is not None], "an observer may not"
        for sub in subs:
            sub.undeclare()
        q.undeclare()
    finally:
        for s in (observer, laptop, exo):
            s.close()


PASSWORDS = {"exo1": "pw-exo", "laptop": "pw-laptop", "observer": "pw-obs", "far-observer": "pw-far"}


def _commands_through(session: zenoh.Session, k: wire.KeyExprs) -> list[str]:
    """Which of the laptop's command kinds reach a queryable from ``session``."""
    kinds = {
        "estop": k.estop, "apply": k.apply, "table": k.table, "state": k.state, "trial": k.trial, "vote": k.vote,
        "session_control": k.session_control,
    }  # fmt: skip
    return [name for name, key in kinds.items() if any(r.ok is not None for r in session.get(key, timeout=1.5))]


def test_every_certificate_and_username_that_do_not_belong_together_get_nothing_through(router):
    d, port = router
    k = wire.keys("exo1")
    exo = client(d, port, "exo1", "pw-exo")
    laptop = client(d, port, "laptop", "pw-laptop")
    reply = lambda q: q.reply(q.key_expr, wire.ok_reply())  # noqa: E731
    served = [exo.declare_queryable(key, reply) for key in (k.estop, k.apply, k.table, k.state, k.trial)]
    served += [laptop.declare_queryable(key, reply) for key in (k.vote, k.session_control)]
    try:
        time.sleep(1.0)
        own = client(d, port, "laptop", "pw-laptop")
        try:
            assert set(_commands_through(own, k)) == {"estop", "apply", "table", "state", "trial", "vote", "session_control"}
        finally:
            own.close()
        for cert in PASSWORDS:
            for user, password in PASSWORDS.items():
                if cert == user:
                    continue
                try:
                    s = client(d, port, user, password, cert=cert)
                except zenoh.ZError:
                    continue  # refused at the door is fine too
                try:
                    assert _commands_through(s, k) == [], f"certificate {cert} with the password of {user}"
                finally:
                    s.close()
        exo_side = client(d, port, "exo1", "pw-exo")  # the exo itself may neither vote nor command
        try:
            assert _commands_through(exo_side, k) == []
        finally:
            exo_side.close()
    finally:
        for q in served:
            q.undeclare()
        laptop.close()
        exo.close()


@pytest.mark.slow
def test_a_far_observer_gets_the_remote_stream_and_status_but_not_the_full_stream(router):
    """The far-observer identity: what a viewer across a thin link needs, never the full-rate
    telemetry (not even through a wildcard subscription), and no command."""
    d, port = router
    k = wire.keys("exo1")
    exo = client(d, port, "exo1", "pw-exo")
    far = client(d, port, "far-observer", "pw-far")
    served = exo.declare_queryable(k.estop, lambda q: q.reply(q.key_expr, wire.ok_reply()))
    try:
        keys = {"full": k.telemetry, "remote": k.remote_telemetry, "status": k.status, "table": k.table_state}
        pubs = {name: exo.declare_publisher(key) for name, key in keys.items()}
        seen: dict[str, list] = {name: [] for name in keys}
        wild: list[str] = []
        subs = [far.declare_subscriber(key, lambda s, name=name: seen[name].append(s)) for name, key in keys.items()]
        subs.append(far.declare_subscriber("exo/**", lambda s: wild.append(str(s.key_expr))))
        time.sleep(1.0)
        deadline = time.monotonic() + 5
        while not (seen["remote"] and seen["status"] and seen["table"]) and time.monotonic() < deadline:
            for pub in pubs.values():
                pub.put(b"sample")
            time.sleep(0.2)
        for pub in pubs.values():  # the full stream has had as many chances as the rest
            pub.put(b"sample")
        time.sleep(0.5)
        assert seen["remote"] and seen["status"] and seen["table"], {n: len(v) for n, v in seen.items()}
        assert not seen["full"], "a far observer must not receive the full-rate telemetry"
        assert k.telemetry not in wild, "not through exo/** either"
        assert not [r for r in far.get(k.estop, timeout=2) if r.ok is not None], "a far observer may not e-stop"
        for sub in subs:
            sub.undeclare()
    finally:
        served.undeclare()
        far.close()
        exo.close()


def test_wrong_password_is_refused(router):
    d, port = router
    with pytest.raises(zenoh.ZError):
        client(d, port, "laptop", "wrong").close()


def test_router_command_starts_and_stops():
    port = free_port()
    cmd = [EXO, "router", "--listen", f"tcp/127.0.0.1:{port}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    try:
        assert "router" in proc.stdout.readline()
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0 and "router stopped" in out


def test_router_stops_when_sigterm_lands_on_another_thread():
    """The kernel may hand a process's SIGTERM to any thread (zenoh has many): the main thread
    must still notice. Here a helper thread takes the signal itself, deterministically."""
    port = free_port()
    code = (
        "import signal, threading, time\n"
        "from exo_protocol import zenoh_router as router\n"
        "def hit():\n"
        "    while signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:  # the router's handler is in place\n"
        "        time.sleep(0.05)\n"
        "    time.sleep(0.5)\n"
        "    signal.pthread_kill(threading.get_ident(), signal.SIGTERM)\n"
        "threading.Thread(target=hit, daemon=True).start()\n"
        f"raise SystemExit(router.main(['--listen', 'tcp/127.0.0.1:{port}']))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "router stopped" in proc.stdout, proc.stderr


def _acl(tmp: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([EXO, "router", "acl", *args], capture_output=True, text=True, timeout=60, cwd=tmp)


@pytest.mark.parametrize(
    "args, why",
    [
        (["--exo", "*"], "exo identity '*'"),
        (["--exo", "exo1", "--observer", "a/b"], "observer identity 'a/b'"),
        (["--exo", "exo1", "--far-observer", "exo1"], "'exo1' is given twice"),
        (["--laptop", "laptop"], "no exo"),
        (["--exo", "\u0435\u0445\u043e1"], "ASCII letters"),  # Cyrillic, looks like exo1
        (["--exo", "exo1", "--listen", "garbage"], "--listen"),
        (["--exo", "exo1", "--listen", "tcp/127.0.0.1:7447"], "a tls/ endpoint"),
        (["--exo", "exo1", "--credentials", ""], "--credentials: a path"),
        (["--exo", "exo1", "--tls-dir", "a\nb"], "--tls-dir: a path"),
    ],
)
def test_router_acl_refuses_identities_it_cannot_write_and_writes_nothing(tmp_path, args, why):
    res = _acl(tmp_path, *args, "--out", "acl.json5")
    assert res.returncode == 2 and why in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "acl.json5").exists()


def test_router_acl_refuses_a_folder_for_out(tmp_path):
    res = _acl(tmp_path, "--exo", "exo1", "--out", "configs/")
    assert res.returncode == 2 and "not a folder" in res.stderr and not (tmp_path / "configs").exists()


def test_router_acl_leaves_no_half_written_config(tmp_path):
    import resource

    def small_files() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (2048, 2048))

    exos = [a for i in range(40) for a in ("--exo", f"exo{i}")]
    res = subprocess.run([EXO, "router", "acl", *exos, "--out", "group.json5"], capture_output=True, text=True, timeout=60,
                         cwd=tmp_path, preexec_fn=small_files)  # fmt: skip
    assert res.returncode == 2 and "could not be written" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "group.json5").exists()
    again = _acl(tmp_path, *exos, "--out", "group.json5")  # and the same command then works
    assert again.returncode == 0 and zenoh.Config.from_file(str(tmp_path / "group.json5"))


def test_router_acl_never_overwrites(tmp_path):
    (tmp_path / "acl.json5").write_text("the clinic's own")
    res = _acl(tmp_path, "--exo", "exo1", "--out", "acl.json5")
    assert res.returncode == 2 and "not overwritten" in res.stderr
    assert (tmp_path / "acl.json5").read_text() == "the clinic's own"


@pytest.mark.slow
def test_with_an_identity_per_exo_one_exo_cannot_publish_or_serve_as_another(router, tmp_path):
    d, _ = router
    port = free_port()
    res = _acl(
        tmp_path, "--exo", "exo1", "--exo", "exo2", "--observer", "observer", "--far-observer", "far-observer",
        "--listen", f"tls/localhost:{port}", "--tls-dir", str(d), "--credentials", str(d / "cred.txt"), "--out", "group.json5",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "2 exos, each publishing and served only under its own id" in res.stdout
    (d / "cred.txt").write_text((d / "cred.txt").read_text() + "exo2:pw-exo2\n")
    proc = subprocess.Popen([EXO, "router", "--config", str(tmp_path / "group.json5")], stdout=subprocess.PIPE, text=True)
    sessions: list[zenoh.Session] = []
    try:
        assert "running" in proc.stdout.readline()
        exo1, exo2 = client(d, port, "exo1", "pw-exo"), client(d, port, "exo2", "pw-exo2")
        laptop, watcher = client(d, port, "laptop", "pw-laptop"), client(d, port, "observer", "pw-obs")
        far = client(d, port, "far-observer", "pw-far")
        sessions = [exo1, exo2, laptop, watcher, far]
        heard: list[tuple[str, bytes]] = []
        far_heard: list[str] = []
        subs = [
            watcher.declare_subscriber("exo/**", lambda s: heard.append((str(s.key_expr), s.payload.to_bytes()))),
            *(far.declare_subscriber(f"exo/exo2/{k}", lambda s: far_heard.append(str(s.key_expr))) for k in ("telemetry", "remote/**")),
        ]
        forged = exo2.declare_queryable("exo/exo1/cmd/estop", lambda q: q.reply(q.key_expr, b"forged"))
        own = exo2.declare_queryable("exo/exo2/cmd/estop", lambda q: q.reply(q.key_expr, b"exo2's own"))
        time.sleep(1.0)
        deadline = time.monotonic() + 5
        want = {("exo/exo1/status", b"by exo1"), ("exo/exo2/status", b"by exo2")}
        while time.monotonic() < deadline and not (want <= set(heard) and far_heard):
            exo1.put("exo/exo1/status", b"by exo1")
            exo2.put("exo/exo2/status", b"by exo2")
            exo2.put("exo/exo1/status", b"exo2 as exo1")
            exo2.put("exo/exo2/telemetry", b"full")
            exo2.put("exo/exo2/remote/telemetry", b"remote")
            time.sleep(0.2)
        assert ("exo/exo1/status", b"by exo1") in heard and ("exo/exo2/status", b"by exo2") in heard
        assert ("exo/exo1/status", b"exo2 as exo1") not in heard, "exo2 must not publish as exo1"
        assert "exo/exo2/remote/telemetry" in far_heard and "exo/exo2/telemetry" not in far_heard
        assert [r.ok.payload.to_bytes() for r in laptop.get("exo/exo2/cmd/estop", timeout=3) if r.ok] == [b"exo2's own"]
        assert not [r for r in laptop.get("exo/exo1/cmd/estop", timeout=2) if r.ok is not None], "exo2 must not answer as exo1"
        for h in (*subs, forged, own):
            h.undeclare()
    finally:
        for s in sessions:
            s.close()
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=20)


def test_the_shipped_sample_grants_what_router_acl_writes_for_its_one_exo():
    """The sample router config and ``exo router acl`` state the same rules twice; they must
    grant the same: ``exo router acl --exo exo1 --observer observer --far-observer far-observer``,
    with the sample's device rules (any exo, ``exo/*``) in place of exo1's own."""
    from exo_protocol.router_acl import access_control

    sample = json.loads(zenoh.Config.from_file(str(ROOT / "config" / "zenoh-router.json5")).get_json("access_control"))
    made = access_control(["exo1"], ["laptop"], ["observer"], ["far-observer"])
    mine = {"exo1-publish": "device-publish", "exo1-serve": "device-serve", "exo1-commanded": "device-commanded"}

    def rules(acl: dict) -> dict[str, tuple]:
        out = {}
        for r in acl["rules"]:
            keys = [k.replace("exo/exo1/", "exo/*/") for k in r["key_exprs"]]
            out[mine.get(r["id"], r["id"])] = (r["permission"], r["flows"], sorted(keys), sorted(r["messages"]))
        return out

    assert rules(sample) == rules(made)
    granted = {p["subjects"][0].split(":")[0]: sorted(mine.get(x, x) for x in p["rules"]) for p in made["policies"]}
    assert {p["subjects"][0]: sorted(p["rules"]) for p in sample["policies"]} == granted
    assert sample["default_permission"] == made["default_permission"] == "deny" and sample["enabled"]

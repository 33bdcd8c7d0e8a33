"""The wheels as a user installs them: what each side's venv holds, and what its commands do
from outside the source tree (:mod:`tests.shipped`)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from tests.shipped import shipped

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("shipped")]  # one worker builds the wheels and venvs

LAPTOP_ONLY = {"viser", "matplotlib", "bleak", "playwright", "scipy", "exo-pbbo", "exo-panel", "exo-bench"}


def run(venv, *args: str, cwd: Path, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(venv.exo), *args], capture_output=True, text=True, timeout=120, cwd=cwd, env=venv.env() | env)


def test_the_exos_venv_holds_the_daemon_and_nothing_of_the_laptop():
    dists = shipped().exo.distributions()
    assert {"exo-daemon", "exo-protocol"} <= set(dists)
    assert not LAPTOP_ONLY & set(dists), f"the exo's venv has {sorted(LAPTOP_ONLY & set(dists))}"


def test_the_laptops_venv_has_every_laptop_command_and_the_benchmarks_stay_out():
    dists = shipped().laptop.distributions()
    assert {"exo-pbbo", "exo-panel", "exo-daemon", "exo-protocol", "viser"} <= set(dists)
    assert "exo-bench" not in dists


def test_exo_status_is_on_both_sides_and_says_when_no_daemon_answers(tmp_path):
    from tests.helpers import free_port

    for venv in (shipped().exo, shipped().laptop):
        helped = run(venv, "--help", cwd=tmp_path)
        assert "    status" in helped.stdout and "    assist" in helped.stdout, helped.stdout
        res = run(venv, "status", "--connect", f"tcp/127.0.0.1:{free_port()}", "--timeout", "1", cwd=tmp_path)
        assert res.returncode == 3 and "Traceback" not in res.stderr and res.stderr.startswith("error: "), res.stderr


def test_the_exos_commands_are_the_daemons_and_a_laptop_command_says_where_it_lives(tmp_path):
    exo = shipped().exo
    helped = run(exo, "--help", cwd=tmp_path)
    assert helped.returncode == 0
    for name in ("daemon", "motors", "assist", "install", "check-config", "status", "router"):
        assert f"    {name}" in helped.stdout, helped.stdout
    for name in ("session", "panel", "demo", "bench"):
        assert f"    {name} " not in helped.stdout, helped.stdout
    res = run(exo, "session", "list", cwd=tmp_path)
    assert res.returncode == 2 and "no command 'session' here" in res.stderr and "Traceback" not in res.stderr


def test_a_fresh_user_runs_the_simulated_daemon_from_the_wheel_with_the_shipped_config(tmp_path):
    exo = shipped().exo
    home = tmp_path / "home"
    res = run(exo, "daemon", "sim", "--duration", "2", cwd=tmp_path, HOME=str(home), XDG_CONFIG_HOME="", EXO_CONFIG_DIR="")
    assert res.returncode == 0, res.stderr[-2000:]
    assert "shutdown complete" in res.stdout
    folder = home / ".config" / "exo-pbbo"
    # only the table, which the daemon writes, lives in the user's folder; the rest is read
    # from the installed files until the user makes a file their own
    assert {p.name for p in folder.iterdir()} == {"profiles.yaml"}
    checked = run(exo, "check-config", cwd=tmp_path, HOME=str(home), XDG_CONFIG_HOME="", EXO_CONFIG_DIR="")
    assert checked.returncode == 0, checked.stderr
    assert f"profiles.yaml {folder / 'profiles.yaml'}" in checked.stdout
    assert "exo.yaml " in checked.stdout and "site-packages/exo_daemon/data/config/exo.yaml" in checked.stdout


def test_the_exo_records_each_run_and_keeps_its_folder_within_bound_from_the_wheel(tmp_path):
    """As under systemd (no --record): ``network.record_every_run`` with the shipped config,
    made the clinic's own; a run's start removes the oldest run beyond ``recordings_keep_mb``."""
    import yaml

    from exo_protocol.recording.reader import info
    from tests.helpers import ExoProc, free_port, wait_for

    exo = shipped().exo
    shipped_config = exo.path.glob("lib/python*/site-packages/exo_daemon/data/config")
    folder, recs = tmp_path / "etc-exo-pbbo", tmp_path / "var-lib-exo-pbbo"
    shutil.copytree(next(shipped_config), folder)
    d = yaml.safe_load((folder / "exo.yaml").read_text())
    d["network"] |= {
        "listen": [f"tcp/127.0.0.1:{free_port()}"],
        "record_every_run": True,
        "recordings_folder": str(recs),
        "recordings_keep_mb": 0.1,
        "recordings_min_free_mb": 0,  # whatever this machine's disk holds
    }
    (folder / "exo.yaml").write_text(yaml.safe_dump(d, sort_keys=False))
    recs.mkdir()
    old = recs / "exo1-20261201T080000Z.mcap"
    old.write_bytes(b"x" * 200_000)
    daemon = ExoProc("daemon", "run", "--config", str(folder), exe=str(exo.exo), env=exo.env() | {"HOME": str(tmp_path / "home")})
    try:
        wait_for(lambda: any(ln.startswith("exo daemon:") for ln in daemon.lines) or daemon.p.poll() is not None, 60, "the start")
        assert any(ln.startswith(f"recordings: removed {old.name} (0.2 MB)") for ln in daemon.lines), daemon.text()
    finally:
        assert daemon.stop() == 0, daemon.text()
    names = [p.name for p in recs.iterdir()]
    assert len(names) == 1 and names[0].startswith("exo1-2") and names[0] != old.name, names
    assert info(recs / names[0]).complete


def test_the_laptop_checks_its_own_files_and_the_exos_and_a_file_of_the_users_own_wins(tmp_path):
    laptop = shipped().laptop
    home = tmp_path / "home"
    env = {"HOME": str(home), "XDG_CONFIG_HOME": "", "EXO_CONFIG_DIR": ""}
    res = run(laptop, "check-config", cwd=tmp_path, **env)
    assert res.returncode == 0, res.stderr
    assert "pbbo.yaml " in res.stdout and "site-packages/exo_pbbo/data/config/pbbo.yaml" in res.stdout
    folder = home / ".config" / "exo-pbbo"
    (folder / "pbbo.yaml").write_text("optimizer: {theta: -1}\n")
    bad = run(laptop, "check-config", cwd=tmp_path, **env)
    assert bad.returncode == 2 and "pbbo.yaml" in bad.stderr and "theta" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.skipif(os.geteuid() != 0, reason="installing creates a system user: root only")
def test_install_from_the_wheel_puts_the_shipped_config_and_unit_in_place(tmp_path):
    exo = shipped().exo
    root = tmp_path / "root"
    (root / "etc").mkdir(parents=True)
    for name in ("passwd", "group", "shadow", "gshadow"):
        (root / "etc" / name).write_text("")
    res = run(exo, "install", "--root", str(root), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    etc = root / "etc" / "exo-pbbo"
    assert {p.name for p in etc.iterdir()} >= {"exo.yaml", "profiles.yaml", "zenoh-router.json5"}
    assert "pbbo.yaml" not in {p.name for p in etc.iterdir()}, "the exo got the laptop's file"
    unit = (root / "etc" / "systemd" / "system" / "exo-daemon.service").read_text()
    assert f"ExecStart={exo.exo} daemon run" in unit


def test_router_acl_from_the_wheel_writes_an_identity_per_exo(tmp_path):
    import json

    args = ["--exo", "exo1", "--exo", "exo2", "--far-observer", "phone", "--out", "group.json5"]
    res = run(shipped().exo, "router", "acl", *args, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    text = (tmp_path / "group.json5").read_text()
    acl = json.loads(text.split("\n", 1)[1])["access_control"]
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["exo2-publish"]["key_exprs"][0] == "exo/exo2/telemetry" and "exo/*/telemetry" not in rules["receive-remote"]["key_exprs"]
    assert {s["id"] for s in acl["subjects"]} == {"exo:exo1", "exo:exo2", "laptop:laptop", "far-observer:phone"}

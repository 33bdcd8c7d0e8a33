"""Every command line a person can get wrong: one line saying what is wrong, no traceback, nothing run."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import free_port

EXO = str(Path(sys.executable).with_name("exo"))


def run(*args: str, stdin: str | None = None, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [EXO, *args], capture_output=True, text=True, input=stdin, timeout=timeout, env=os.environ | {"PYTHONUNBUFFERED": "1"}
    )


def one_line_refusal(res: subprocess.CompletedProcess, code: int, words: str) -> None:
    assert res.returncode == code, (res.returncode, res.stdout[-500:], res.stderr[-1500:])
    assert "Traceback" not in res.stderr and "Traceback" not in res.stdout, res.stderr
    assert words in res.stderr, res.stderr


@pytest.mark.slow
def test_config_files_that_are_not_config(tmp_path):
    (tmp_path / "binary.yaml").write_bytes(b"\x00\x01\x02 not yaml")
    one_line_refusal(run("daemon", "sim", "--config", str(tmp_path / "binary.yaml"), "--duration", "1"), 2, "is a binary file")
    (tmp_path / "dir.yaml").mkdir()
    one_line_refusal(run("daemon", "sim", "--config", str(tmp_path / "dir.yaml" / "exo.yaml"), "--duration", "1"), 2, "no such file")
    empty = tmp_path / "empty-folder"
    empty.mkdir()
    one_line_refusal(run("daemon", "run", "--config", str(empty)), 78, "holds no exo.yaml")  # a config error: no restart
    one_line_refusal(run("check-config", "--config", str(tmp_path / "nope")), 2, "not a folder")
    (tmp_path / "dup.yaml").write_text("control:\n  kp: 1.0\n  kp: 2.0\n")
    one_line_refusal(run("daemon", "sim", "--config", str(tmp_path / "dup.yaml"), "--duration", "1"), 2, "key 'kp' appears twice")
    (tmp_path / "bogus.yaml").write_text('network:\n  listen: ["bogus://x"]\n')
    one_line_refusal(
        run("daemon", "sim", "--config", str(tmp_path / "bogus.yaml"), "--duration", "1"),
        2,
        "network.listen[0]: 'bogus://x' is not an endpoint",
    )


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--duration", "nan"], "--duration must be a finite number"),
        (["--duration", "-1"], "--duration must be a finite number >= 0"),
        (["--pace", "0"], "--pace must be a finite number > 0"),
        (["--pace", "-2"], "--pace must be a finite number > 0"),
        (["--speed", "nan"], "--speed must be a finite number > 0"),
        (["--until-m", "inf"], "--until-m must be a finite number"),
    ],
)
def test_numbers_that_would_run_forever_or_nowhere_are_refused_at_the_start(args, words):
    one_line_refusal(run("daemon", "sim", *args), 2, words)


@pytest.mark.parametrize(
    "cmd",
    [
        ["daemon", "sim", "--network", "--duration", "1", "--listen", "bogus://x"],
        ["daemon", "sim", "--network", "--duration", "1", "--connect", "tcp/1.2.3.4:99999"],
        ["session", "run", "--add-wearer", "--wearer", "w", "--connect", "bogus://x"],
        ["panel", "--connect", "tcp/nohost"],
        ["assist", "on", "--connect", "bogus://x"],
    ],
    ids=["daemon-listen", "daemon-connect", "session", "panel", "assist"],
)
def test_a_bad_endpoint_is_one_line(cmd, tmp_path):
    if cmd[0] == "session":
        cmd = ["session", "--store", str(tmp_path / "s.db"), *cmd[1:]]
    res = run(*cmd)
    assert res.returncode in (2, 3), res.stderr
    assert "Traceback" not in res.stderr and "endpoint" in res.stderr, res.stderr


@pytest.mark.slow
@pytest.mark.parametrize("seed", ["-1", "9223372036854775808", "1.5"])
def test_a_seed_numpy_or_sqlite_would_refuse_later_is_refused_before_anything_is_stored(tmp_path, seed):
    store = tmp_path / "s.db"
    why = f"expected a non-negative integer of at most 2**63 - 1, got '{seed}'"
    for flag in ("--seed", "--simulated-wearer"):
        res = run("session", "--store", str(store), "run", "--add-wearer", "--wearer", "w", flag, seed)
        one_line_refusal(res, 2, f"argument {flag}: {why}")
    assert not store.exists()
    one_line_refusal(run("demo", "--out", str(tmp_path / "demo"), "--wearer-seed", seed), 2, f"argument --wearer-seed: {why}")
    one_line_refusal(run("study", "synth", "--study", str(tmp_path / "study"), "--seed", seed), 2, f"argument --seed: {why}")
    one_line_refusal(run("bench", "outdoor", "--seeds", f"101,{seed}", "--out", str(tmp_path / "b")), 2, f"argument --seeds: {why}")
    one_line_refusal(run("daemon", "sim", "--seed", seed, "--duration", "1"), 2, f"argument --seed: {why}")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_negative_simulation_seed_in_the_config_names_the_key(tmp_path):
    (tmp_path / "exo.yaml").write_text("simulation:\n  seed: -1\n")
    res = run("daemon", "sim", "--config", str(tmp_path / "exo.yaml"), "--duration", "1")
    one_line_refusal(res, 2, "simulation.seed: expected a value >= 0")


def test_two_daemons_on_one_port(tmp_path):
    port = free_port()
    first = subprocess.Popen([EXO, "daemon", "sim", "--network", "--listen", f"tcp/127.0.0.1:{port}", "--duration", "0", "--pace", "1"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert "simulated exo" in first.stdout.readline()
        res = run("daemon", "sim", "--network", "--listen", f"tcp/127.0.0.1:{port}", "--duration", "1")
        one_line_refusal(res, 3, "cannot listen on")
    finally:
        first.terminate()
        first.communicate(timeout=20)


@pytest.mark.slow
def test_ctrl_d_at_the_vote_prompt_stops_with_the_resume_hint(tmp_path):
    port = free_port()
    daemon = subprocess.Popen([EXO, "daemon", "sim", "--network", "--listen", f"tcp/127.0.0.1:{port}", "--duration", "0", "--pace", "4"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert "simulated exo" in daemon.stdout.readline()
        res = run("session", "--store", str(tmp_path / "s.db"), "run",
            "--add-wearer", "--wearer", "w", "--prompt", "--votes", "2", "--validation", "0",
                  "--strides", "1", "--connect", f"tcp/127.0.0.1:{port}", stdin="", timeout=120)  # fmt: skip
        assert res.returncode == 130, res.stderr
        assert "run the same command again to resume" in res.stderr and "Traceback" not in res.stderr
    finally:
        daemon.terminate()
        daemon.communicate(timeout=20)


def test_each_benchmark_has_its_own_help_and_a_missing_name_lists_them():
    res = run("bench", "pbbo", "--help")
    assert res.returncode == 0 and "--botorch-sessions" in res.stdout, res.stdout
    res = run("bench", "control", "--help")
    assert res.returncode == 0 and "--rate-hz" in res.stdout, res.stdout
    res = run("bench")
    assert res.returncode == 2 and "pbbo, control" in res.stdout and "Traceback" not in res.stderr
    one_line_refusal(run("bench", "nope"), 2, "invalid choice: 'nope'")


def test_the_two_ways_of_resuming_a_session_point_to_each_other():
    paused = " ".join(run("session", "resume", "--help").stdout.split())
    assert "Un-pause the running session" in paused and "goes on with `exo session run --resume ID`" in paused, paused
    stored = " ".join(run("session", "run", "--help").stdout.split())
    assert "go on with this stored session id (a running, paused one: `exo session resume`)" in stored, stored


@pytest.mark.slow
def test_output_piped_into_a_reader_that_stops_early_is_no_traceback(tmp_path):
    store = str(tmp_path / "s.db")
    assert run("wearer", "--store", store, "add", "kim").returncode == 0
    for args in (["bench", "pbbo", "--help"], ["wearer", "--store", store, "show", "kim"], ["check-config"]):
        res = subprocess.run(f"{EXO} {' '.join(args)} | true", shell=True, capture_output=True, text=True, timeout=60)
        assert "Traceback" not in res.stderr and "BrokenPipe" not in res.stderr, (args, res.stderr)


@pytest.mark.parametrize(
    "args, words",
    [(["--update-hz", "0"], "--update-hz must be a finite number > 0"), (["--scene-hz", "-1"], "--scene-hz must be a finite number > 0"),
     (["--update-hz", "nan"], "--update-hz must be a finite number > 0"), (["--plot-points", "1"], "--plot-points must be >= 2")],
)  # fmt: skip
def test_panel_refresh_options_that_cannot_work_are_refused_at_the_start(args, words):
    one_line_refusal(run("panel", "--connect", "tcp/127.0.0.1:1", "--observer-port", "-1", *args), 2, words)


def test_bench_pbbo_settings_slips_are_one_line():
    one_line_refusal(run("bench", "pbbo", "--pbbo", "nope=1"), 2, "'nope' is not a PbBO setting")
    one_line_refusal(run("bench", "pbbo", "--part", "speed", "--pbbo", "beta0=6"), 2, "use it with --part wearers")
    one_line_refusal(run("bench", "pbbo", "--first-wearer", "3"), 2, "--first-wearer must be 0 or from 24 to 49976")

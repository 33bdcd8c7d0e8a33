"""`exo session run` as a process on the simulated exo: it says how long the session will likely
take and, when the stopping rule ends it early, why."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.helpers import ExoProc, free_port, wait_for

EXO = str(Path(sys.executable).with_name("exo"))
ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_session_run_says_likely_done_and_stops_early_saying_why(tmp_path):
    cfg = tmp_path / "config"
    shutil.copytree(ROOT / "config", cfg)
    pbbo = yaml.safe_load((cfg / "pbbo.yaml").read_text())
    pbbo["optimizer"]["n_candidates"] = 300
    pbbo["protocol"] |= {"walking_budget_s": 0}
    # a lenient rule, so that a short simulated session settles well before its maximum of 12
    # whatever its votes are (they follow the torque the simulated wearer felt, which the
    # machine's load changes)
    pbbo["protocol"]["stopping"] |= {"rule": "settled", "min_votes": 4, "settled_votes": 1, "jnd_nm": 4.0, "p_beats": 0.5,
                                       "typical_votes": 10}
    (cfg / "pbbo.yaml").write_text(yaml.safe_dump(pbbo))
    store = tmp_path / "s.db"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    daemon = ExoProc("daemon", "sim", "--network", "--listen", endpoint, "--profiles", str(cfg / "profiles.yaml"), "--duration", "0",
                     "--pace", "4")  # fmt: skip
    try:
        wait_for(lambda: any("simulated exo" in ln for ln in daemon.lines), 30, "the daemon")
        res = subprocess.run(
            [EXO, "session", "--store", str(store), "run", "--add-wearer", "--wearer", "kim", "--speed", "1.0", "--pbbo-config",
             str(cfg / "pbbo.yaml"), "--simulated-wearer", "3", "--votes", "12", "--validation", "1", "--strides", "1",
             "--connect", endpoint],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
    finally:
        daemon.stop()
    assert res.returncode == 0, (res.stdout[-2000:], res.stderr[-2000:])
    assert "likely done in about 10 comparisons, then 1 validation pairs" in res.stdout, res.stdout
    found = re.search(r"stopped after (\d+) comparisons: the recommendation has not moved beyond 4 Nm for \d+ votes?"
                      r" and beats the next candidate with p = 0\.\d\d", res.stdout)  # fmt: skip
    assert found, res.stdout
    assert 4 <= int(found.group(1)) < 12
    assert "Traceback" not in res.stderr

"""Which way a positive profile torque turns the hip: the mapping, the loop's desired torque, the
power a simulated walk's assistance puts into the hip, and the setting's validation."""

import dataclasses
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from exo_daemon.assembly import build_daemon
from exo_daemon.control.observers import Recorder
from exo_daemon.control.profile_limits import Admitted
from exo_daemon.control.table_file import load_profile_table
from exo_daemon.settings import load_exo_config
from exo_daemon.simulation.backend import SimulatedMotors
from exo_daemon.simulation.walker import Treadmill
from exo_protocol.config_loader import ConfigError
from exo_protocol.profile import Profile
from exo_protocol.profile_curve import torque_at_phase
from exo_protocol.torque_convention import DEFAULT_PROFILE_POSITIVE, joint_sign, to_joint, to_profile
from tests.helpers import EXO

ROOT = Path(__file__).resolve().parents[2] / "config"

CFG = load_exo_config()
TRIAL = Admitted(Profile(15.0, 6.0, 37.0, 1.0, 65.0, -8.0))


def test_the_mapping_is_one_sign_and_its_own_inverse():
    assert DEFAULT_PROFILE_POSITIVE == "extension" == CFG.control.profile_positive
    assert joint_sign("extension") == -1.0 and joint_sign("flexion") == 1.0
    x = np.array([-3.0, 0.0, 2.5])
    np.testing.assert_array_equal(to_joint(x, "extension"), -x)
    np.testing.assert_array_equal(to_joint(x, "flexion"), x)
    for positive in ("extension", "flexion"):
        np.testing.assert_array_equal(to_profile(to_joint(x, positive), positive), x)
        assert to_joint(4.0, positive) == 4.0 * joint_sign(positive)
    for bad in ("Extension", "", "forward"):
        with pytest.raises(ValueError, match="profile_positive: expected one of extension, flexion"):
            joint_sign(bad)


def _walk(positive: str, seconds: float, trial: Admitted | None = None) -> list:
    cfg = dataclasses.replace(CFG, control=dataclasses.replace(CFG.control, profile_positive=positive))
    rec = Recorder()
    with build_daemon(cfg, load_profile_table(), SimulatedMotors(cfg, Treadmill(1.0)), observers=[rec]) as dm:
        if trial is not None:
            dm.profile.set_trial(trial)
        dm.loop.supervisor.request_assist()
        dm.loop.run(seconds)
    full = [s for s in rec.samples if s.t > 3.0 and s.state == "assist" and s.assist_share >= 1.0 and not s.stopping]
    return [s for s in full if s.phase is not None]


@pytest.mark.parametrize("positive", ["extension", "flexion"])
def test_the_loop_maps_the_profile_into_the_joint_convention(positive):
    samples = _walk(positive, 6.0, TRIAL)
    assert len(samples) > 300
    phase = np.array([s.phase for s in samples])
    tau_d = np.array([s.legs["left"].tau_d for s in samples])
    np.testing.assert_allclose(tau_d, joint_sign(positive) * torque_at_phase(TRIAL, phase), atol=1e-9)
    # the assistance is on: the strap's true torque follows the desired one, sign and all
    true = np.array([s.legs["left"].tau_true for s in samples])
    assert np.corrcoef(true, tau_d)[0, 1] > 0.9


@pytest.mark.slow
def test_a_simulated_walk_is_assisted_with_extension_and_braked_with_flexion():
    """P = tau * qd (W, both flexion +) over whole cycles: the power the exo puts into the hip."""
    power = {}
    for positive in ("extension", "flexion"):
        samples = _walk(positive, 8.0)
        for leg in ("left", "right"):
            power[positive, leg] = float(np.mean([s.legs[leg].tau_true * s.legs[leg].qd for s in samples]))
    for leg in ("left", "right"):
        assert power["extension", leg] > 2.0, power
        assert power["flexion", leg] < -2.0, power


def test_a_bad_profile_positive_is_refused_naming_the_key(tmp_path):
    p = tmp_path / "exo.yaml"
    for bad in ("sideways", 1, None):
        p.write_text(yaml.safe_dump({"control": {"profile_positive": bad}}))
        with pytest.raises(ConfigError, match="control.profile_positive"):
            load_exo_config(p)
    folder = tmp_path / "config"
    shutil.copytree(ROOT, folder)
    d = yaml.safe_load((folder / "exo.yaml").read_text())
    d["control"]["profile_positive"] = "sideways"
    (folder / "exo.yaml").write_text(yaml.safe_dump(d))
    res = subprocess.run([EXO, "check-config", "--config", str(folder)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stdout + res.stderr
    assert "control.profile_positive: expected one of 'extension', 'flexion'" in res.stderr and "Traceback" not in res.stderr
    assert load_exo_config(ROOT / "exo.yaml").control.profile_positive == "extension"  # shipped, named
    assert "profile_positive:" in (ROOT / "exo.yaml").read_text()


def test_motors_check_says_which_way_a_positive_profile_torque_turns_the_thigh():
    res = subprocess.run([EXO, "motors", "check"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert "its position must grow" in res.stdout
    assert "control.profile_positive: extension" in res.stdout and "negative motor torque" in res.stdout
    assert "backwards (hip extension)" in res.stdout

"""Treadmill tracking with one setting changed at a time (issue 33's torque figures).

    python docs/measurements/2026-12-23-outdoor-torque-probe.py SPEED [VARIANT ...]

Each variant walks the simulated treadmill at SPEED m/s for 25 s (simulated time) and prints
the run's figures (estimate vs desired, true vs desired, Nm RMS). ``ndob_x`` was 0.1 when these
ran; ``default`` is the shipped config of the tree it runs in. A variant not named below is
read as settings, ``section.field=value`` joined by commas (e.g.
``control.ndob_x=0.06,simulation.seed=4242``).
"""

import sys

from exo_bench.control import treadmill_run
from exo_daemon.control.table_file import load_profile_table
from exo_daemon.settings import ExoConfig, load_exo_config
from exo_protocol.config_loader import build, to_dict

VARIANTS: dict[str, dict[str, float | str | bool]] = {
    "default": {},
    "no_current_lag": {"simulation.current_lag_s": 0.0},
    "no_vel_noise": {"simulation.velocity_noise": 0.0},
    "no_rate_limit": {"actuator.rate_limit_nm_s": 1e4, "actuator.release_rate_nm_s": 1e4},
    "ndob_x_0.2": {"control.ndob_x": 0.2},
    "ndob_x_0.1": {"control.ndob_x": 0.1},
    "ndob_x_0.05": {"control.ndob_x": 0.05},
    "ndob_x_0.03": {"control.ndob_x": 0.03},
    "ndob_x_0.02": {"control.ndob_x": 0.02},
    "x05_lead3": {"control.ndob_x": 0.05, "control.stride_lead_s": 0.003},
    "x05_lead1": {"control.ndob_x": 0.05, "control.stride_lead_s": 0.001},
    "x05_lg1": {"control.ndob_x": 0.05, "control.learning_gain": 0.8},
    "x05_damp3": {"control.ndob_x": 0.05, "simulation.strap_damping": 3.0},
    "no_overrun": {"gait.speed_overrun": False},
    "kd_0.002": {"control.kd": 0.002},
    "kd_0.005": {"control.kd": 0.005},
    "kp_0.8": {"control.kp": 0.8},
    "kp_1.2": {"control.kp": 1.2},
    "vel_measured": {"control.ndob_velocity": "measured"},
    "ff_encoder": {"control.acceleration_feedforward": "encoder"},
    "x03_kp_0.8": {"control.ndob_x": 0.03, "control.kp": 0.8},
    "resid_15": {"control.ndob_residual_cutoff_hz": 15.0},
    "resid_25": {"control.ndob_residual_cutoff_hz": 25.0},
    "resid_40": {"control.ndob_residual_cutoff_hz": 40.0},
    "resid_12": {"control.ndob_residual_cutoff_hz": 12.0},
    "resid_20": {"control.ndob_residual_cutoff_hz": 20.0},
    "x05_resid_15": {"control.ndob_x": 0.05, "control.ndob_residual_cutoff_hz": 15.0},
    "x06_resid_15": {"control.ndob_x": 0.06, "control.ndob_residual_cutoff_hz": 15.0},
    "x05_resid_12": {"control.ndob_x": 0.05, "control.ndob_residual_cutoff_hz": 12.0},
    "measured_vc60": {"control.ndob_velocity": "measured", "control.velocity_cutoff_hz": 60.0},
    "measured_vc30": {"control.ndob_velocity": "measured", "control.velocity_cutoff_hz": 30.0},
    "measured_x0.1": {"control.ndob_velocity": "measured", "control.ndob_x": 0.1},
}


def _settings(text: str) -> dict[str, float | str | bool]:
    out: dict[str, float | str | bool] = {}
    for item in text.split(","):
        key, _, raw = item.partition("=")
        try:
            out[key] = int(raw) if raw.lstrip("-").isdigit() else float(raw)
        except ValueError:
            out[key] = {"true": True, "false": False}.get(raw, raw)
    return out


def main() -> None:
    base, table = load_exo_config(), load_profile_table()
    speed = float(sys.argv[1])
    for name in sys.argv[2:] or list(VARIANTS):
        d = to_dict(base)
        for key, val in (VARIANTS[name] if name in VARIANTS else _settings(name)).items():
            section, field = key.split(".")
            d[section][field] = val
        f = treadmill_run(build(ExoConfig, d), table, speed, 25.0)
        print(name, {k: round(x, 4) for k, x in f.items() if isinstance(x, float)}, flush=True)


if __name__ == "__main__":
    main()

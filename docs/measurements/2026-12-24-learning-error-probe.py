"""Treadmill and ``test``-route torque figures of one set of settings (the learning's error).

    python docs/measurements/2026-12-24-learning-error-probe.py LABEL SETTINGS|default

``SETTINGS`` is ``section.field=value`` joined by commas (e.g. ``control.learning_error=estimate``),
read as ``2026-12-23-outdoor-torque-probe.py`` reads them. Prints one JSON line: for the
simulated treadmill (25 s) at 0.6, 1.0, 1.4 m/s with seed 0 and at 1.0, 1.4 m/s with seed 4242,
(estimate vs desired, true vs desired, estimate vs true), Nm RMS; then the ``test`` route's
(seed 7) torque and step figures (``exo_bench.outdoor.figures``).
"""

import importlib.util
import json
import sys
from pathlib import Path

from exo_bench.control import treadmill_run
from exo_bench.outdoor import figures, walk_route
from exo_daemon.control.table_file import load_profile_table
from exo_daemon.settings import ExoConfig, load_exo_config
from exo_protocol.config_loader import build, to_dict

_spec = importlib.util.spec_from_file_location("probe", Path(__file__).with_name("2026-12-23-outdoor-torque-probe.py"))
assert _spec is not None and _spec.loader is not None
_probe = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_probe)


def main() -> None:
    label, text = sys.argv[1], sys.argv[2]
    d = to_dict(load_exo_config())
    for key, val in ({} if text == "default" else _probe._settings(text)).items():
        section, field = key.split(".")
        d[section][field] = val
    cfg = build(ExoConfig, d)
    out: dict = {}
    for speed, seed in ((0.6, 0), (1.0, 0), (1.4, 0), (1.0, 4242), (1.4, 4242)):
        d2 = to_dict(cfg)
        d2["simulation"]["seed"] = seed
        f = treadmill_run(build(ExoConfig, d2), load_profile_table(), speed, 25.0)
        keys = ("rmse_estimate_vs_desired_nm", "rmse_true_vs_desired_nm", "rmse_estimate_vs_true_nm")
        out[f"{speed}/{seed}"] = [round(f[k], 4) for k in keys]
    cols, walker, dt = walk_route(cfg, "test", 7)
    fg = figures(cols, walker, dt, 4, cfg.actuator.rate_limit_nm_s)
    out["test/7"] = {k: round(v, 4) for k, v in fg.items() if k.startswith(("track_", "irregular_max_step", "irregular_rate"))}
    print(label, json.dumps(out), flush=True)


if __name__ == "__main__":
    main()

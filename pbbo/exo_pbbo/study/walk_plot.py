"""The picture of an outdoor walk: true and estimated speed, the assistance's share and the
torque error (true minus desired, Nm) over the distance walked (m), one PNG per walk.

Grey bands mark where the wearer stands or sits, the shaded background the grade (uphill
red, downhill blue), so a reader sees where the estimate lags (after a start, at a change of
pace) and where it drifts (on a slope). ``exo bench outdoor`` draws each route it walks,
``exo demo`` its route (from ``exo daemon sim --walk-file``). Uses matplotlib (the laptop's
dependency, not the daemon's), imported only when a picture is drawn.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from exo_daemon.simulation.walk_record import ACTIVITY

ACTIVITY_WALK = ACTIVITY["walk"]


def _decimate(n: int, at_most: int = 20_000) -> slice:
    return slice(None, None, max(1, n // at_most))


def draw_walk(cols: dict[str, np.ndarray], title: str, path: Path) -> Path:
    """Draw the recorded columns of one walk (:class:`exo_daemon.simulation.walk_record.WalkRecorder`) into ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sl = _decimate(len(cols["t"]))
    x = cols["distance"][sl]
    fig, ax = plt.subplots(3, 1, figsize=(12, 8), sharex=True, constrained_layout=True)
    still = cols["activity"][sl] != ACTIVITY_WALK
    slope = cols["slope"][sl]
    for a in ax:
        ymin, ymax = 0.0, 1.0
        a.fill_between(x, ymin, ymax, where=still, color="0.85", transform=a.get_xaxis_transform(), linewidth=0)
        a.fill_between(x, ymin, ymax, where=slope > 0.005, color="tab:red", alpha=0.08, transform=a.get_xaxis_transform(), linewidth=0)
        a.fill_between(x, ymin, ymax, where=slope < -0.005, color="tab:blue", alpha=0.08, transform=a.get_xaxis_transform(), linewidth=0)
    ax[0].plot(x, cols["speed_true"][sl], color="k", lw=1.0, label="true")
    ax[0].plot(x, cols["speed"][sl], color="tab:orange", lw=1.0, label="estimate")
    ax[0].set_ylabel("speed (m/s)")
    ax[0].legend(loc="upper right")
    ax[1].plot(x, cols["share"][sl], color="tab:green", lw=1.0)
    ax[1].set_ylabel("assistance share")
    ax[1].set_ylim(-0.05, 1.05)
    err_l = (cols["tt_l"] - cols["td_l"])[sl]
    err_r = (cols["tt_r"] - cols["td_r"])[sl]
    ax[2].plot(x, err_l, lw=0.6, label="left")
    ax[2].plot(x, err_r, lw=0.6, alpha=0.7, label="right")
    ax[2].set_ylabel("true - desired (Nm)")
    ax[2].set_xlabel("distance walked (m); grey: standing or sitting; red / blue: uphill / downhill")
    ax[2].legend(loc="upper right")
    ax[0].set_title(title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path

"""The laptop's part of ``exo check-config`` (entry-point group ``exo_pbbo.config_checks``):
``pbbo.yaml``, ``protocol.yaml`` if there is one, and what the laptop's and the exo's files
promise together."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from exo_protocol.config_loader import ConfigError, load_yaml

if TYPE_CHECKING:
    from exo_daemon.settings import ExoConfig


def problems(files: Callable[[str], Path], exo: ExoConfig | None) -> list[str]:
    """Problems of the laptop's files (``files``: a file's name -> where it is read from);
    ``exo`` is the daemon's config if it loaded.

    The laptop's safe bounds must never ask the daemon for more torque than its limiter
    allows (``actuator.peak_torque``): the daemon would refuse those proposals."""
    from exo_pbbo.session.protocol_cli import ProtocolFile
    from exo_pbbo.settings import load_pbbo_config

    out = []
    pbbo = None
    try:
        pbbo = load_pbbo_config(files("pbbo.yaml"))
    except ConfigError as err:
        out.append(f"config error: {err}")
    if files("protocol.yaml").exists():
        try:
            load_yaml(ProtocolFile, files("protocol.yaml"))
        except ConfigError as err:
            out.append(f"config error: {err}")
    if exo is not None and pbbo is not None:
        peak = exo.actuator.peak_torque
        for name in ("b1", "b2", "b3"):
            lo, hi = getattr(pbbo.safe_bounds, name)
            if max(abs(lo), abs(hi)) > peak:
                out.append(
                    f"config error: pbbo.yaml: safe_bounds.{name}: [{lo:g}, {hi:g}] Nm reaches beyond exo.yaml's"
                    f" actuator.peak_torque {peak:g} Nm: the daemon would refuse those proposals"
                )
    return out

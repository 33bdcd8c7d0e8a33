"""``exo check-config``: load ``exo.yaml``, ``pbbo.yaml`` and ``profiles.yaml`` as the daemon
and the session would, and say what is wrong, file and key path first.

Beyond each file's own rules it checks what the files promise together: the laptop's safe
bounds (``pbbo.yaml``) never ask the daemon for more torque than its limiter allows
(``actuator.peak_torque``), and a ``profiles.yaml`` that does not load is reported with what
the daemon would do instead (start with assistance off, on its last good table if any).
Exit status 0 when everything loads, 2 otherwise.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from shared.config_loader import DEFAULT_CONFIG_DIR, ConfigError


def problems(folder: Path) -> list[str]:
    """Every problem with the config in ``folder``, each a line naming the file and the key."""
    from daemon.control.table_file import last_good_path, load_tables
    from daemon.settings import load_exo_config
    from pbbo.settings import load_pbbo_config

    out = []
    exo = pbbo = None
    try:
        exo = load_exo_config(folder / "exo.yaml")
    except ConfigError as err:
        out.append(f"config error: {err}")
    try:
        pbbo = load_pbbo_config(folder / "pbbo.yaml")
    except ConfigError as err:
        out.append(f"config error: {err}")
    if (folder / "protocol.yaml").exists():
        from pbbo.session.protocol_cli import ProtocolFile
        from shared.config_loader import load_yaml

        try:
            load_yaml(ProtocolFile, folder / "protocol.yaml")
        except ConfigError as err:
            out.append(f"config error: {err}")
    if exo is not None:
        profiles = folder / "profiles.yaml"
        loaded = load_tables(profiles, exo.safe_bounds, exo.actuator.peak_torque)
        if loaded.problem is not None:
            backup = last_good_path(profiles)
            would = f"the daemon would start with assistance off, {'on ' + backup.name if loaded.source else 'with no table'}"
            out.append(f"config error: {loaded.problem.split('; ')[0]}; {would}")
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo check-config", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", type=Path, default=None, help="the config folder (default $EXO_CONFIG_DIR or the repository's config/)")
    args = ap.parse_args(argv)
    folder = args.config or DEFAULT_CONFIG_DIR
    if not folder.is_dir():
        print(f"config error: {folder}: not a folder (name the folder that holds exo.yaml, pbbo.yaml, profiles.yaml)", file=sys.stderr)
        return 2
    found = problems(folder)
    for line in found:
        print(line, file=sys.stderr)
    if found:
        return 2
    print(f"config OK ({folder})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

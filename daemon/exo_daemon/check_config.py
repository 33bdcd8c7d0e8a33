"""``exo check-config``: load the config files as the daemon and the session would, and say
what is wrong, file and key path first.

The daemon's own files are checked here: ``exo.yaml`` (and that the motor backend it names,
``motors.backend``, is installed and loads) and ``profiles.yaml`` (a table that does not load
is reported with what the daemon would do instead: start with assistance off, on its last
good table if any). The laptop's distribution adds its checks through the
entry-point group ``exo_pbbo.config_checks`` (``pbbo.yaml``, ``protocol.yaml``, and that the
laptop's safe bounds never ask for more torque than the daemon's limiter allows); on the
exo's computer, where it is not installed, only the daemon's files are checked.
Exit status 0 when everything loads (a line starting ``warning:`` may say what it means, e.g.
a table with no rows), 2 otherwise. ``exo.yaml`` must name every key of every section (the
defaults are in the shipped file), so a file cut short names the first key it lost.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from importlib.metadata import entry_points
from pathlib import Path

from exo_daemon.settings import ExoConfig
from exo_protocol.config_loader import ConfigError, config_file, shipped_config_files

#: where a config file is read from: its name -> its path
Resolve = Callable[[str], Path]
#: a check of another distribution: (where its files are, the daemon's config or None if it did not load) -> problems
Check = Callable[[Resolve, "ExoConfig | None"], list[str]]
CHECKS_GROUP = "exo_pbbo.config_checks"


def daemon_problems(files: Resolve) -> tuple[list[str], ExoConfig | None]:
    """The problems of the daemon's files (``files``: a name -> where it is read), and its config if it loads."""
    from exo_daemon.control.table_file import last_good_path, load_tables
    from exo_daemon.motors.backend import backend_class
    from exo_daemon.settings import load_exo_config

    out: list[str] = []
    try:
        exo = load_exo_config(files("exo.yaml"))
    except ConfigError as err:
        return [f"config error: {err}"], None
    try:
        backend_class(exo.motors.backend)
    except ConfigError as err:
        out.append(f"config error: exo.yaml: {err}")
    profiles = files("profiles.yaml")
    loaded = load_tables(profiles, exo.safe_bounds, exo.actuator.peak_torque)
    if loaded.problem is not None:
        backup = last_good_path(profiles)
        would = f"the daemon would start with assistance off, {'on ' + backup.name if loaded.source else 'with no table'}"
        out.append(f"config error: {loaded.problem.split('; ')[0]}; {would}")
    elif not len(loaded.tables.active()):
        out.append(f"warning: {profiles.name} has no rows in the table that assists: no assistance at any speed until one is set")
    return out, exo


def problems(files: Resolve) -> list[str]:
    """Every problem with the config files ``files`` finds, each a line naming the file and the key."""
    out, exo = daemon_problems(files)
    for ep in entry_points(group=CHECKS_GROUP):
        check: Check = ep.load()
        out += check(files, exo)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo check-config", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", type=Path, default=None, help="a config folder (default: $EXO_CONFIG_DIR, else your own files"
                    " in ~/.config/exo-pbbo and the shipped ones for the rest)")  # fmt: skip
    args = ap.parse_args(argv)
    files: Resolve = config_file
    if args.config is not None:
        folder: Path = args.config
        if not folder.is_dir():
            print(f"config error: {folder}: not a folder (name the folder that holds exo.yaml, pbbo.yaml, profiles.yaml)", file=sys.stderr)
            return 2
        files = folder.joinpath
    try:
        found = problems(files)
        used = {name: files(name) for name in sorted(shipped_config_files()) if name.endswith(".yaml")}
    except ConfigError as err:
        found, used = [f"config error: {err}"], {}
    for line in found:
        print(line, file=sys.stderr)
    if any(not line.startswith("warning:") for line in found):
        return 2
    print("config OK: " + "; ".join(f"{name} {path}" for name, path in used.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

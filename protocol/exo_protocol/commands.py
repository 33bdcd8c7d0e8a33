"""The ``exo`` subcommands this distribution adds (entry-point group ``exo_pbbo.commands``)."""

from exo_protocol.cli import Command

ROUTER = Command("a Zenoh router (TLS, user/password, ACL from a config file)", "exo_protocol.zenoh_router:main")
STATUS = Command(
    "the daemon's state, faults, mode, wearer and table, lease, laptop, speed and cadence (--watch, --json)", "exo_protocol.status_cli:main"
)

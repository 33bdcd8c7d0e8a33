"""The ``exo`` subcommand of the web panel (entry-point group ``exo_pbbo.commands``)."""

from exo_protocol.cli import Command

PANEL = Command("the web panel (live plots, votes, e-stop; read-only observer view)", "exo_panel.cli:main")

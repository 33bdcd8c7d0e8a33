"""The laptop's ``exo`` subcommands (entry-point group ``exo_pbbo.commands``)."""

from exo_protocol.cli import Command

DEMO = Command("the whole product on the simulated exo: sessions at 3 speeds, then the outdoor route", "exo_pbbo.demo:main")
SESSION = Command(
    "preference sessions: run, list, show, export, report, check, restore; pause and resume the running one",
    "exo_pbbo.session.cli:main",
)
WEARER = Command(
    "wearers: list, add, edit, show, select (whose table assists), accept a session's profile", "exo_pbbo.session.wearer_cli:main"
)
PROTOCOL = Command("a study protocol of timed conditions (No Exo, Assist Off, Assist On)", "exo_pbbo.session.protocol_cli:main")
RECORDING = Command(
    "MCAP recordings: run (over Zenoh), fetch (from the exo), info, expand (for Foxglove), export csv/parquet, hr (a strap)",
    "exo_pbbo.study.cli:recording_main",
)
STUDY = Command("a study's outcomes: synth, add (recording, metabolic, EMG), report WEARER, group", "exo_pbbo.study.cli:study_main")
